"""Q networks (§3.2, Fig. 5-7): fully connected ReLU layers, plain or with a dueling head."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, QValueActor
from torchrl.modules.models import DuelingMlpDQNet

from hopper_rl.env.rules import NUM_ACTIONS
from hopper_rl.errors import HopperError

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}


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


def make_qnet(agent: Any, obs_dim: int, num_states: int | None = None) -> nn.Module:
    """``obs_dim`` -> 4 Q-values. ``agent.dueling`` uses TorchRL's ``DuelingMlpDQNet`` (separate
    value and advantage streams, Q = V + A - mean(A)) with the paper's layer sizes instead of its
    wide ELU defaults."""
    if agent.get("table", False):
        if obs_dim != 1 or not num_states:
            raise HopperError("agent.table needs env.observation=index")
        return QTable(num_states, float(agent.get("table_init", 0.0)))
    hidden = [int(h) for h in agent.hidden]
    if (agent.dueling and not hidden) or (hidden and min(hidden) < 1):
        raise HopperError(f"agent.hidden must list positive layer sizes (at least one for dueling), got {hidden}")
    if agent.activation not in ACTIVATIONS:
        raise HopperError(f"agent.activation must be one of {sorted(ACTIVATIONS)}, got {agent.activation!r}")
    act = ACTIVATIONS[agent.activation]
    if agent.dueling:
        return DuelingMlpDQNet(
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
