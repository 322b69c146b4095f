"""Q networks (§3.2, Fig. 5-7): fully connected ReLU layers, plain or with a dueling head.

Three readings the paper leaves open are options (defaults: today's networks):

- ``agent.dueling_form``: ``mean`` (default) is TorchRL's ``DuelingMlpDQNet``,
  ``Q = V + A - mean_a(A)``; ``paper`` is Eqs. 14-15 as printed, ``Q = V + A``
  (:class:`PaperDuelingMlpDQNet`: the same streams, parameters and initialisation, only the
  combination differs; V and A are then not identifiable, which the centring exists to fix).
- ``agent.layers_per_levels``: ``null`` (default) keeps ``agent.hidden``. An integer ``k`` applies
  §3's "the number of layers grows with the number of height levels" as the rule
  ``max(1, ceil(levels / k))`` hidden layers of ``agent.hidden[0]`` units (15 for the paper), where
  ``levels`` is the number of height levels the map spans, ``max - min + 1``
  (:func:`count_height_levels`).
- ``agent.fourier_octaves``: ``0`` (default, the paper) feeds the observation to the first layer
  as it is. ``L > 0`` puts a fixed Fourier-feature encoding in front of the MLP
  (:class:`FourierFeatures`: each input ``x`` also as ``sin(2^l π x)``, ``cos(2^l π x)``,
  ``l < L``; :class:`EncodedQNet`). Why: an MLP on a cell's 2-8 coordinates learns smooth
  functions of them first (spectral bias; Tancik et al., NeurIPS 2020, "Fourier features let
  networks learn high frequency functions in low dimensional domains"), while Q* changes sharply
  from one cell to the next (hazard cliffs, action gaps of 10^-3 of its range):
  ``experiments/mechanism/README.md`` §5 fits Q* with and without it. The encoding has no
  parameters (its frequencies are a buffer, not in the ``state_dict``), so the observation stays
  the paper's and the network's weights the only thing learned.
- ``agent.weight_init``: ``torch`` (default) keeps PyTorch's own initialisation of ``nn.Linear``
  (Kaiming-uniform weights, uniform biases, both scaled by ``1/sqrt(fan_in)``); ``tutorial`` is the
  public DQN tutorial's (``experiments/screens/tutorial.md``): every weight ``N(0, 0.3)``, every
  bias ``0.1``, in every layer and head (:func:`tutorial_init`).
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, QValueActor
from torchrl.modules.models import DuelingMlpDQNet

from hopper_rl.env.rules import NUM_ACTIONS
from hopper_rl.errors import HopperError

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
DUELING_FORMS = ("mean", "paper")
WEIGHT_INITS = ("torch", "tutorial")
TUTORIAL_WEIGHT_STD, TUTORIAL_BIAS = 0.3, 0.1  # tf.random_normal_initializer(0., 0.3), tf.constant_initializer(0.1)


class FourierFeatures(nn.Module):
    """A fixed encoding ``x [..., d] -> [..., d (1 + 2L)]``: ``x``, then ``sin(2^l π x)`` and
    ``cos(2^l π x)`` for ``l = 0 .. L-1`` (NeRF's positional encoding with octave frequencies,
    deterministic, so every seed and map gets the same one). With the observations scaled to
    ``[-1, 1]`` by the map size, octave ``l`` has a period of ``2^(1-l)``: the last of ``L = 6``
    is just under one cell of a 30-cell side."""

    def __init__(self, octaves: int) -> None:
        super().__init__()
        if isinstance(octaves, bool) or int(octaves) != octaves or int(octaves) < 1:
            raise HopperError(f"agent.fourier_octaves must be a non-negative integer, got {octaves!r}")
        self.octaves = int(octaves)
        self.register_buffer("freqs", math.pi * 2.0 ** torch.arange(self.octaves, dtype=torch.float32),
                             persistent=False)

    def out_features(self, in_features: int) -> int:
        return in_features * (1 + 2 * self.octaves)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        xf = (x.unsqueeze(-1) * self.freqs).flatten(-2)
        return torch.cat([x, xf.sin(), xf.cos()], -1)


class EncodedQNet(nn.Module):
    """``body(encoding(x))``: a Q network (TorchRL ``MLP`` or dueling) behind a fixed
    :class:`FourierFeatures` encoding. Its ``state_dict`` is the body's under ``body.``."""

    def __init__(self, encoding: FourierFeatures, body: nn.Module) -> None:
        super().__init__()
        self.encoding, self.body = encoding, body

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(self.encoding(x))


class PaperDuelingMlpDQNet(DuelingMlpDQNet):
    """The dueling head of Eqs. 14-15 as printed, ``Q = V + A``, on TorchRL's
    ``DuelingMlpDQNet`` (whose own forward subtracts ``mean(A)``)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.features(x)
        return self.value(x) + self.advantage(x)


def count_height_levels(levels: Any) -> int:
    """The number of height levels a level map spans, ``max - min + 1``."""
    flat = torch.as_tensor(levels)
    return int(flat.max() - flat.min()) + 1


def hidden_sizes(agent: Any, height_levels: int | None = None) -> list[int]:
    """The hidden layer sizes: ``agent.hidden``, or with ``agent.layers_per_levels = k`` the rule
    ``[agent.hidden[0]] * max(1, ceil(height_levels / k))``."""
    hidden = [int(h) for h in agent.hidden]
    k = agent.get("layers_per_levels", None)
    if k is None:
        return hidden
    if isinstance(k, bool) or int(k) != k or int(k) < 1:
        raise HopperError(f"agent.layers_per_levels must be a positive integer or null, got {k!r}")
    if not hidden or hidden[0] < 1:
        raise HopperError(f"agent.layers_per_levels needs agent.hidden[0] as the layer width, got {hidden}")
    if height_levels is None or height_levels < 1:
        raise HopperError("agent.layers_per_levels needs the map's number of height levels "
                          "(make_qnet(..., height_levels=count_height_levels(terrain.levels)))")
    return [hidden[0]] * max(1, math.ceil(height_levels / int(k)))


class QTable(nn.Module):
    """One learnable Q-value per (cell, action), read by the ``index`` observation: tabular
    Q-learning in DQN form.

    ``init`` matters: with γ = 1, values that start above the truth (optimistic) sink by only the
    step cost per sweep, while values that start below it (pessimistic, e.g. the hazard reward) rise
    from the goal outwards, one cell per sweep, as in Bellman-Ford."""

    def __init__(self, num_states: int, init: float = 0.0) -> None:
        super().__init__()
        self.q = nn.Parameter(torch.full((num_states, NUM_ACTIONS), float(init)))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.q[obs.squeeze(-1).long()]


@torch.no_grad()
def tutorial_init(net: nn.Module) -> nn.Module:
    """The DQN tutorial's initialisation, in place: every ``nn.Linear`` weight drawn from
    ``N(0, 0.3)`` and every bias set to ``0.1`` (from torch's global generator, so a seed fixes it)."""
    for module in net.modules():
        if isinstance(module, nn.Linear):
            nn.init.normal_(module.weight, 0.0, TUTORIAL_WEIGHT_STD)
            if module.bias is not None:
                nn.init.constant_(module.bias, TUTORIAL_BIAS)
    return net


def make_qnet(agent: Any, obs_dim: int, num_states: int | None = None,
              height_levels: int | None = None) -> nn.Module:
    """``obs_dim`` -> 4 Q-values, initialised as ``agent.weight_init`` says (:func:`tutorial_init`
    for ``tutorial``); see :func:`_make_qnet` for the architecture."""
    init = str(agent.get("weight_init", "torch"))
    if init not in WEIGHT_INITS:
        raise HopperError(f"agent.weight_init must be one of {WEIGHT_INITS}, got {init!r}")
    if init != "torch" and agent.get("table", False):
        raise HopperError("agent.weight_init=tutorial is for networks; a Q table starts at agent.table_init")
    net = _make_qnet(agent, obs_dim, num_states, height_levels)
    return tutorial_init(net) if init == "tutorial" else net


def _make_qnet(agent: Any, obs_dim: int, num_states: int | None = None,
               height_levels: int | None = None) -> nn.Module:
    """``obs_dim`` -> 4 Q-values. ``agent.dueling`` uses TorchRL's ``DuelingMlpDQNet`` (separate
    value and advantage streams, Q = V + A - mean(A); ``agent.dueling_form=paper``: Q = V + A) with
    the paper's layer sizes instead of its wide ELU defaults. ``height_levels`` (the map's, see
    :func:`count_height_levels`) is needed only by ``agent.layers_per_levels``."""
    if agent.get("table", False):
        if agent.get("fourier_octaves", 0):
            raise HopperError("agent.fourier_octaves encodes a network's input; a Q table has none (set it to 0)")
        if obs_dim != 1 or not num_states:
            raise HopperError("agent.table needs env.observation=index")
        return QTable(num_states, float(agent.get("table_init", 0.0)))
    octaves = agent.get("fourier_octaves", 0)
    if octaves in (0, None):
        return _make_body(agent, obs_dim, height_levels)
    encoding = FourierFeatures(octaves)
    return EncodedQNet(encoding, _make_body(agent, encoding.out_features(obs_dim), height_levels))


def _make_body(agent: Any, obs_dim: int, height_levels: int | None) -> nn.Module:
    """The MLP or dueling network of :func:`_make_qnet` on ``obs_dim`` inputs."""
    hidden = hidden_sizes(agent, height_levels)
    if (agent.dueling and not hidden) or (hidden and min(hidden) < 1):
        raise HopperError(f"agent.hidden must list positive layer sizes (at least one for dueling), got {hidden}")
    if agent.activation not in ACTIVATIONS:
        raise HopperError(f"agent.activation must be one of {sorted(ACTIVATIONS)}, got {agent.activation!r}")
    act = ACTIVATIONS[agent.activation]
    form = agent.get("dueling_form", "mean")
    if form not in DUELING_FORMS:
        raise HopperError(f"agent.dueling_form must be one of {DUELING_FORMS}, got {form!r}")
    if agent.dueling:
        return (PaperDuelingMlpDQNet if form == "paper" else DuelingMlpDQNet)(
            NUM_ACTIONS,
            out_features_value=1,
            mlp_kwargs_feature={
                "in_features": obs_dim, "num_cells": hidden[:-1], "out_features": hidden[-1],
                "activation_class": act, "activate_last_layer": True,
            },
            mlp_kwargs_output={"in_features": hidden[-1], "depth": 0},
        )
    # hidden=[] and bias=false on a one-hot input is a Q table: tabular Q-learning in DQN form.
    return MLP(in_features=obs_dim, out_features=NUM_ACTIONS, num_cells=hidden, activation_class=act,
               bias_last_layer=bool(agent.get("bias", True)))


def make_actor(qnet: nn.Module, action_spec: TensorSpec) -> QValueActor:
    """The greedy Q-value actor around ``qnet``, reading ``observation`` and writing
    ``action``/``action_value``; ``action_spec`` is the unbatched (per-rover) action spec."""
    return QValueActor(qnet, in_keys=["observation"], spec=action_spec)
