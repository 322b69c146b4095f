"""K independent agents of the DQN family as one set of TorchRL parts, gradients by autograd.

The one training engine (:mod:`hopper_rl.train.engine`) trains K agents at once (K = 1 for a
single run) with these parts, each a TorchRL class or a subclass of one:

- :class:`StackedQNet` -- K copies of :func:`hopper_rl.agents.make_qnet`'s network as one
  ``nn.Module`` whose parameters carry a leading agent dimension (weights ``[K, in, out]``,
  ``torch.baddbmm``); wrapped in TorchRL's ``QValueActor`` for the loss.
- :class:`GroupDQNLoss` -- TorchRL's ``DQNLoss`` (its parameters, target parameters, keys,
  ``HardUpdate`` and optimiser plumbing) for ``[K, B]`` batches: each agent's loss is the
  (importance-weighted) mean over its own minibatch, and the loss returned is their sum, so the
  gradient autograd computes for agent k is exactly its own loss's gradient.
- ``HardUpdate`` (TorchRL's, through :class:`GroupHardUpdate`) copies the online weights into the
  target weights, or ``SoftUpdate`` (:class:`GroupSoftUpdate`, ``agent.target_tau``) moves them
  part of the way; ``torch.optim`` (built from TorchRL's optimiser node) steps them. RMSProp,
  Adam and SGD are elementwise, so one optimiser over stacked weights is K optimisers.
- :class:`GroupReplayBuffer` -- TorchRL's ``ReplayBuffer`` over :class:`StackedStorage` (one
  ``[K, capacity, width]`` tensor, written in lockstep) and a per-agent ``Sampler``
  (:class:`~hopper_rl.agents.batched.BatchedPrioritizedSampler`, the segment variant, or
  :class:`BatchedUniformSampler`).

Where a stock call's per-call cost mattered at K = 1 (a frame is a few hundred microseconds), a
subclass overrides that one call; each override is listed in its class's docstring with what it
saves (measured in ``benchmarks/results/engine_parts.md``).

Independence: every op is elementwise or batched over the leading agent dimension, so agent k's
numbers only ever meet agent k's. That makes an agent's results independent of its companions'
*values* at a fixed group shape (bit for bit, tested); batched kernels may sum in another order
for another number of agents, so across group sizes results agree in distribution only.
"""

from __future__ import annotations

import copy
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.data import ReplayBuffer, RoundRobinWriter
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage
from torchrl.modules import MLP, QValueActor
from torchrl.modules.models import DuelingMlpDQNet
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate
from torchrl.objectives.utils import distance_loss

from hopper_rl.agents.networks import ACTIVATIONS, EncodedQNet, FourierFeatures, PaperDuelingMlpDQNet, QTable
from hopper_rl.env.rules import NUM_ACTIONS
from hopper_rl.errors import HopperError

__all__ = ["BatchedUniformSampler", "GroupDQNLoss", "GroupHardUpdate", "GroupReplayBuffer", "GroupSoftUpdate",
           "StackedQNet", "StackedQTable", "StackedStorage", "TransitionFields", "stack_qnets"]


def _linears(net: nn.Module) -> list[tuple[str, nn.Linear]]:
    return [(name, m) for name, m in net.named_modules() if isinstance(m, nn.Linear)]


class StackedQNet(nn.Module):
    """K copies of :func:`hopper_rl.agents.make_qnet`'s network (TorchRL ``MLP``, ``DuelingMlpDQNet``
    or :class:`~hopper_rl.agents.networks.PaperDuelingMlpDQNet`), each with its own weights:
    ``x [K, B, in] -> Q [K, B, 4]``.

    Built from the K single networks (agent k starts with exactly the weights its own seed gives
    ``make_qnet``) and exported back to their ``state_dict`` format (:meth:`state_dict_of`), so a
    job's checkpoint loads into ``make_qnet`` like any other. Layer i is a weight ``[K, in, out]``
    and a bias ``[K, 1, out]`` (``torch.baddbmm``); a dueling head's advantage (4) and value (1)
    outputs are one ``[K, h, 5]`` layer followed by the fixed linear combination ``mix``
    (V + A - mean A, or the paper's V + A): one small matmul instead of slicing and combining.

    Why one flat parameter (the layers are views of it, taken in :meth:`forward`): the optimiser
    then steps one tensor. ``torch.optim.RMSprop.step`` over the paper net's six tensors cost
    ~4x its cost over one (``benchmarks/results/engine_parts.md``), a large share of a frame at
    K = 1. Autograd accumulates every view's gradient into the flat parameter's."""

    def __init__(self, nets: list[nn.Module], activation: str) -> None:
        super().__init__()
        if not nets:
            raise HopperError("a group needs at least one agent")
        # agent.fourier_octaves: the same fixed encoding in front of every agent's body, applied
        # once to the stacked input; the layers below are the bodies', named under ``body.``
        self.encoding, prefix = None, ""
        if isinstance(nets[0], EncodedQNet):
            if not all(isinstance(n, EncodedQNet) and n.encoding.octaves == nets[0].encoding.octaves for n in nets):
                raise HopperError("the agents of one group need the same agent.fourier_octaves")
            self.encoding, prefix = FourierFeatures(nets[0].encoding.octaves), "body."
            nets = [n.body for n in nets]
        elif any(isinstance(n, EncodedQNet) for n in nets):
            raise HopperError("the agents of one group need the same agent.fourier_octaves")
        first = nets[0]
        if isinstance(first, DuelingMlpDQNet):
            self.form = "paper" if isinstance(first, PaperDuelingMlpDQNet) else "mean"
            hidden = [_linears(n.features) for n in nets]
            heads = [_linears(n.advantage) + _linears(n.value) for n in nets]
            if any(len(h) != 2 for h in heads):
                raise HopperError("grouped dueling networks need single-layer value and advantage heads")
            names = [f"features.{name}" for name, _ in hidden[0]]
            self.names = [[n] for n in names] + [["advantage.0", "value.0"]]
        elif isinstance(first, MLP):
            self.form = "plain"
            layers = [_linears(n) for n in nets]
            hidden, heads = [lay[:-1] for lay in layers], [[lay[-1]] for lay in layers]
            self.names = [[name] for name, _ in layers[0]]
        else:
            raise HopperError(f"a group trains MLP and dueling Q networks, not {type(first).__name__}")
        self.names = [[prefix + n for n in names] for names in self.names]
        heads = [[m for _, m in t] for t in heads]
        if len({tuple(tuple(m.weight.shape) for m in [m for _, m in h] + t)
                for h, t in zip(hidden, heads, strict=True)}) != 1:
            raise HopperError("the agents of one group need the same network shape "
                              f"(got hidden layers {sorted({tuple(m.out_features for _, m in h) for h in hidden})}); "
                              "with agent.layers_per_levels, maps spanning different numbers of height "
                              "levels must run as separate sweeps")
        if activation not in ACTIVATIONS:
            raise HopperError(f"agent.activation must be one of {sorted(ACTIVATIONS)}, not {activation!r}")
        self.act = ACTIVATIONS[activation]()
        self.num_agents = len(nets)
        per_layer = [[[m] for _, m in h] for h in hidden]
        for k, t in enumerate(heads):
            per_layer[k].append(t)
        self.depth = len(per_layer[0])
        if any(m.bias is None for layer in per_layer for group in layer for m in group):
            if not all(m.bias is None for layer in per_layer for m in layer[-1]) or any(
                    m.bias is None for layer in per_layer for group in layer[:-1] for m in group):
                raise HopperError("grouped networks need biases in every hidden layer and the same head")
        self.has_bias = [all(m.bias is not None for m in per_layer[0][i]) for i in range(self.depth)]
        pieces: list[torch.Tensor] = []
        self.shapes: list[tuple[str, torch.Size]] = []
        with torch.no_grad():
            for i in range(self.depth):
                w = torch.stack([torch.cat([m.weight.T for m in layer[i]], 1) for layer in per_layer])
                pieces.append(w.reshape(-1))
                self.shapes.append((f"weight_{i}", w.shape))
                if self.has_bias[i]:
                    b = torch.stack([torch.cat([m.bias for m in layer[i]])[None] for layer in per_layer])
                    pieces.append(b.reshape(-1))
                    self.shapes.append((f"bias_{i}", b.shape))
        self.flat = nn.Parameter(torch.cat(pieces).clone())
        if self.form == "plain":
            self.mix = None
        else:
            eye = torch.eye(4)
            self.register_buffer("mix", torch.cat([eye - 0.25 if self.form == "mean" else eye, torch.ones(1, 4)]))

    def split(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Views of a tensor laid out like :attr:`flat` (weights, a target copy, optimiser state)."""
        out, at = {}, 0
        for name, shape in self.shapes:
            n = shape.numel()
            out[name] = flat[at: at + n].view(shape)
            at += n
        return out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # With autograd on, the layers are fresh views of the parameter (the graph runs through
        # them); without it (acting, targets, evaluations), views of its detached alias taken once:
        # they share its storage, so the optimiser's and HardUpdate's in-place writes show in them.
        if torch.is_grad_enabled() and self.flat.requires_grad:
            parts = self.split(self.flat)
        else:
            parts = self.__dict__.get("_frozen_views")
            if parts is None or parts["_of"] is not self.flat:
                parts = self.__dict__["_frozen_views"] = {**self.split(self.flat.detach()), "_of": self.flat}
        if self.encoding is not None:
            x = self.encoding(x)
        for i in range(self.depth):
            w, b = parts[f"weight_{i}"], parts.get(f"bias_{i}")
            x = torch.bmm(x, w) if b is None else torch.baddbmm(b, x, w)
            if i < self.depth - 1:
                x = self.act(x)
        return x if self.mix is None else torch.matmul(x, self.mix)

    # -- one agent's slice, in make_qnet's state_dict format ----------------------------------------
    def state_dict_of(self, k: int, flat: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Agent k's network as the single network's ``state_dict`` (loads into ``make_qnet``), from
        :attr:`flat` or from a tensor laid out like it (a target copy, optimiser state)."""
        parts = self.split((self.flat if flat is None else flat).detach())
        out: dict[str, torch.Tensor] = {}
        for i, names in enumerate(self.names):
            w, b = parts[f"weight_{i}"][k], parts.get(f"bias_{i}")
            sizes = [4, 1] if len(names) == 2 else [w.shape[1]]
            at = 0
            for name, size in zip(names, sizes, strict=True):
                out[f"{name}.weight"] = w[:, at: at + size].T.clone()
                if b is not None:
                    out[f"{name}.bias"] = b[k, 0, at: at + size].clone()
                at += size
        return out

    def flat_from(self, states: list[dict[str, torch.Tensor]]) -> torch.Tensor:
        """The inverse of :meth:`state_dict_of` over the K agents: a tensor laid out like :attr:`flat`."""
        if len(states) != self.num_agents:
            raise ValueError(f"{len(states)} agent states for {self.num_agents} agents")
        pieces = []
        for i, names in enumerate(self.names):
            pieces.append(torch.stack([torch.cat([s[f"{n}.weight"].T for n in names], 1) for s in states]).reshape(-1))
            if self.has_bias[i]:
                pieces.append(torch.stack([torch.cat([s[f"{n}.bias"] for n in names]) for s in states]).reshape(-1))
        return torch.cat(pieces)


class StackedQTable(nn.Module):
    """K Q tables (:class:`~hopper_rl.agents.networks.QTable`, read by the ``index`` observation) as
    one flat parameter ``[K * cells * 4]``: ``x [K, B, 1] -> Q [K, B, 4]`` by one gather.

    Agents on maps of different sizes share the largest map's row count; agent k only ever reads
    (and, through autograd's gather backward, writes) its own map's rows. :meth:`state_dict_of` and
    :meth:`flat_from` convert to and from the single table's ``state_dict`` (``{"q": [cells_k, 4]}``),
    so a job's checkpoint loads into ``make_qnet``."""

    def __init__(self, tables: list[QTable]) -> None:
        super().__init__()
        if not tables:
            raise HopperError("a group needs at least one agent")
        self.num_agents = len(tables)
        self.cells = [int(t.q.shape[0]) for t in tables]
        self.rows = max(self.cells)
        with torch.no_grad():
            flat = torch.zeros(self.num_agents, self.rows, NUM_ACTIONS)
            for k, t in enumerate(tables):
                flat[k, : self.cells[k]] = t.q
        self.flat = nn.Parameter(flat.reshape(-1))

    def table(self, flat: torch.Tensor | None = None) -> torch.Tensor:
        return (self.flat if flat is None else flat).view(self.num_agents, self.rows, NUM_ACTIONS)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        flat = self.flat if torch.is_grad_enabled() else self.flat.detach()
        index = x.squeeze(-1).long()
        return self.table(flat).gather(1, index.unsqueeze(-1).expand(*index.shape, NUM_ACTIONS))

    def state_dict_of(self, k: int, flat: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        return {"q": self.table((self.flat if flat is None else flat).detach())[k, : self.cells[k]].clone()}

    def flat_from(self, states: list[dict[str, torch.Tensor]]) -> torch.Tensor:
        if len(states) != self.num_agents:
            raise ValueError(f"{len(states)} agent states for {self.num_agents} agents")
        out = torch.zeros(self.num_agents, self.rows, NUM_ACTIONS)
        for k, s in enumerate(states):
            out[k, : self.cells[k]] = s["q"]
        return out.reshape(-1)


def stack_qnets(nets: list[nn.Module], activation: str) -> StackedQNet | StackedQTable:
    """The K agents' networks (``make_qnet``'s) as one stacked module: Q tables or networks."""
    if all(isinstance(n, QTable) for n in nets):
        return StackedQTable(nets)
    if any(isinstance(n, QTable) for n in nets):
        raise HopperError("the agents of one group are all Q tables or all Q networks")
    return StackedQNet(nets, activation)


class GroupDQNLoss(DQNLoss):
    """TorchRL's ``DQNLoss`` for K agents: ``[K, B]`` batches, per-agent reduction, summed.

    TD(0) target ``y = r + discount * Q_target(s', a*)`` with ``discount = γ (1 - terminated)``
    (as the replay memory stores it), ``a*`` the target net's argmax or, for Double DQN, the online
    net's; per agent ``distance(Q(s, a), y)`` (TorchRL's ``distance_loss``: l2, l1 or smooth_l1)
    reduced as ``DQNLoss`` reduces it (``mean``: weighted ``Σ w l / Σ w``, or plain mean; ``sum``),
    then summed over agents.

    Overrides: :meth:`forward` (the ``LossModule`` interface: a ``[K, B]`` TensorDict in, a
    TensorDict with ``loss`` and ``td_error`` out) runs the stacked network directly instead of
    swapping parameters in with ``to_module`` three times per call, as ``DQNLoss.forward`` does;
    the target network is a copy of the online one whose tensors *are* the loss's target
    parameters (bound once, so ``HardUpdate``'s in-place copies reach it). :meth:`terms` is the same
    computation on plain tensors, for the engine's hot path (no TensorDict built per update)."""

    def __init__(self, actor: QValueActor, qnet: StackedQNet, gamma: float, **fields: Any) -> None:
        if not fields.setdefault("delay_value", True):  # its target network is the loss's target parameters
            raise HopperError("agent.torchrl.loss.delay_value=false: the engine needs a target network")
        super().__init__(actor, **fields)
        self.gamma = float(gamma)
        self.mean = self.reduction == "mean"
        # not registered as submodules: the optimiser takes loss.parameters(), which already hold
        # the online weights (value_network_params) once
        self.__dict__["online"] = qnet
        self.__dict__["target"] = copy.deepcopy(qnet).requires_grad_(False)

    def bind_target(self) -> None:
        """Make :attr:`target` use the loss's target tensors (again after they are replaced)."""
        actor = QValueActor(self.target, in_keys=["observation"], spec=self.value_network.spec)
        self.target_value_network_params.to_module(actor)

    @torch.no_grad()
    def td_target(self, reward: torch.Tensor, next_obs: torch.Tensor, discount: torch.Tensor,
                  q_next_online: torch.Tensor | None = None) -> torch.Tensor:
        """``r + discount * Q_target(s', a*)``; ``next_obs [K, n, D]``, the rest ``[K, n]``."""
        q_next = self.target(next_obs)
        if self.double_dqn:
            chooser = self.online(next_obs) if q_next_online is None else q_next_online
        else:
            chooser = q_next
        best = q_next.gather(-1, chooser.argmax(-1, keepdim=True)).squeeze(-1)
        return reward + discount * best

    def terms(self, obs: torch.Tensor, action: torch.Tensor, reward: torch.Tensor, next_obs: torch.Tensor,
              discount: torch.Tensor, weight: torch.Tensor | None = None, rides: int = 0
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(loss summed over agents, per-agent losses [K], TD targets [K, n], TD errors [K, n - rides])``
        for ``obs [K, n, D]``
        (the last ``rides`` rows ride along: their TD targets are computed, they do not enter the
        loss), ``action``/``weight [K, n - rides]``."""
        b = obs.shape[1] - rides
        if self.double_dqn:  # the chooser Q(s', .) from the same online pass as Q(s, .)
            q_all = self.online(torch.cat([obs[:, :b], next_obs], 1))
            q, q_next = q_all[:, :b], q_all[:, b:].detach()
        else:
            q, q_next = self.online(obs[:, :b]), None
        y = self.td_target(reward, next_obs, discount, q_next)
        pred = q.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        per = distance_loss(pred, y[:, :b], self.loss_function)
        if weight is not None:
            per = per * weight
            agent_loss = per.sum(1) / weight.sum(1) if self.mean else per.sum(1)
        else:
            agent_loss = per.mean(1) if self.mean else per.sum(1)
        return agent_loss.sum(), agent_loss.detach(), y, (pred - y[:, :b]).detach()

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        keys, nxt = self.tensor_keys, tensordict.get("next")
        discount = self.gamma * (~nxt.get(keys.terminated).squeeze(-1)).float()
        loss, _, _, td = self.terms(tensordict.get("observation"), tensordict.get(keys.action),
                                    nxt.get(keys.reward).squeeze(-1), nxt.get("observation"), discount,
                                    tensordict.get(keys.priority_weight, None))
        tensordict.set(keys.priority, td.pow(2).unsqueeze(-1), inplace=True)  # as DQNLoss: the squared TD error
        return TensorDict(loss=loss)


class IntervalStep:
    """A target updater whose :meth:`step` acts on every ``value_network_update_interval``-th call
    (TorchRL's ``HardUpdate`` schedule: calls N, 2N, ...) and otherwise only counts, so the
    parameter walk of TorchRL's step runs only when it changes something. ``counter`` is the calls
    since the last update, as ``HardUpdate`` keeps it (checkpoints hold it for either updater)."""

    counter: int
    value_network_update_interval: int

    def step(self) -> None:
        if self.counter + 1 >= self.value_network_update_interval:
            super().step()  # type: ignore[misc]  (the TorchRL updater this is mixed into)
            self.counter = 0
        else:
            self.counter += 1


class GroupHardUpdate(IntervalStep, HardUpdate):
    """TorchRL's ``HardUpdate``, stepped once per learning step; copies every
    ``value_network_update_interval``-th call, as TorchRL's does (:class:`IntervalStep`: without
    walking every parameter pair on the calls that do not copy)."""


class GroupSoftUpdate(IntervalStep, SoftUpdate):
    """TorchRL's ``SoftUpdate`` (Polyak averaging, ``target <- target + tau (online - target)``),
    applied on every ``value_network_update_interval``-th learning step (CleanRL's ``tau`` with its
    ``target_network_frequency``; an interval of 1 is TorchRL's every-step update, and ``tau = 1``
    is :class:`GroupHardUpdate`'s copy)."""

    def __init__(self, loss_module: Any, *, tau: float | None = None, eps: float | None = None,
                 value_network_update_interval: int = 1) -> None:
        super().__init__(loss_module, tau=tau, eps=eps)  # TorchRL's node carries both; SoftUpdate takes one
        self.value_network_update_interval = int(value_network_update_interval)
        self.counter = 0


class TransitionFields:
    """The layout of a stored transition: one row of ``2 * obs_dim + 3`` floats (observation,
    action, reward, next observation, discount ``γ (1 - terminated)``), and with ``with_move`` one
    more, the move's index ``cell * 4 + action`` on its map (``agent.dedup_weights`` counts copies
    of a move in a minibatch by it). A minibatch for all K agents is then one gather (a tensor per
    field would cost a gather each), and since a move's row depends only on the cell and the
    action, the engine builds every row once and stores one per rover and frame."""

    def __init__(self, obs_dim: int, with_move: bool = False) -> None:
        self.obs_dim = d = int(obs_dim)
        self.with_move = bool(with_move)
        self.width = 2 * d + 3 + int(self.with_move)
        self.action_column, self.next_obs_columns = d, slice(d + 2, 2 * d + 2)
        self.reward_column, self.discount_column = d + 1, 2 * d + 2

    def rows(self, obs: torch.Tensor, action: torch.Tensor, reward: torch.Tensor, next_obs: torch.Tensor,
             discount: torch.Tensor, move: torch.Tensor | None = None) -> torch.Tensor:
        """Transitions as rows ``[n, width]``: ``obs``/``next_obs`` ``[n, D]``, the rest ``[n]``."""
        columns = [obs, action[:, None], reward[:, None], next_obs, discount[:, None]]
        if self.with_move:
            if move is None:
                raise ValueError("these rows carry the move's index: pass move")
            columns.append(move[:, None])
        return torch.cat([c.to(torch.float32) for c in columns], 1)

    def view(self, rows: torch.Tensor) -> dict[str, torch.Tensor]:
        """The fields of rows ``[..., width]`` (views; ``action`` and ``move`` as long)."""
        d = self.obs_dim
        out = {"obs": rows[..., :d], "action": rows[..., d].long(), "reward": rows[..., d + 1],
               "next_obs": rows[..., self.next_obs_columns], "discount": rows[..., self.discount_column]}
        if self.with_move:
            out["move"] = rows[..., self.discount_column + 1].long()
        return out


class StackedStorage(Storage):
    """A TorchRL ``Storage`` of ``capacity`` slots, each holding one transition per agent (a row
    ``[K, width]``: every agent stores one transition per frame, so one write cursor serves all).

    ``get(index)`` with ``index [K, B]`` gathers agent k's rows from agent k's slots: one gather
    for all agents' minibatches. Rows are :func:`transition_width` floats (the engine builds every
    move's row once, so a frame stores one looked-up row: :class:`TransitionFields`)."""

    def __init__(self, num_agents: int, capacity: int, width: int) -> None:
        super().__init__(max_size=int(capacity))
        self.data = torch.zeros(int(num_agents), int(capacity), int(width))
        self.size = 0

    def set(self, cursor: int | torch.Tensor, data: torch.Tensor, *, set_cursor: bool = True) -> None:
        """One slot (``cursor`` an int, ``data [K, width]``) or several (``cursor [n]``, ``data [K, n, width]``)."""
        self.data[:, cursor] = data
        self.size = max(self.size, int(cursor if isinstance(cursor, int) else cursor.max()) + 1)

    def get(self, index: torch.Tensor) -> torch.Tensor:
        return self.data.gather(1, index.unsqueeze(-1).expand(-1, -1, self.data.shape[-1]))

    def __len__(self) -> int:
        return self.size

    def state_dict(self) -> dict[str, Any]:
        return {"data": self.data[:, : self.size].clone(), "size": self.size}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        size = int(state_dict["size"])
        self.data[:, :size] = state_dict["data"]
        self.size = size

    def _empty(self) -> None:
        self.data.zero_()
        self.size = 0


class BatchedUniformSampler(Sampler):
    """Uniform sampling for K agents: agent k's ``B`` indices from its own uniform draws."""

    def __init__(self, generators: list[torch.Generator] | None = None) -> None:
        self.generators = generators

    def sample_from_uniform(self, uniform: torch.Tensor, size: int) -> tuple[torch.Tensor, dict]:
        return (uniform * size).long().clamp_(max=size - 1), {}

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        if self.generators is None:
            raise RuntimeError("BatchedUniformSampler.sample needs one generator per agent")
        uniform = torch.stack([torch.rand(batch_size, generator=g) for g in self.generators])
        return self.sample_from_uniform(uniform, len(storage))

    def extend(self, index: Any) -> None:
        return None

    def update_priority(self, *args: Any, **kwargs: Any) -> None:
        return None

    def _empty(self) -> None:
        return None

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        return None

    def dumps(self, path: Any) -> None:
        return None

    def loads(self, path: Any) -> None:
        return None


def _rows(rows: torch.Tensor) -> torch.Tensor:
    """The collate function of :class:`GroupReplayBuffer`: the gathered rows are the batch."""
    return rows


class GroupReplayBuffer(ReplayBuffer):
    """TorchRL's ``ReplayBuffer`` for K agents over a :class:`StackedStorage` and a per-agent
    sampler, written by TorchRL's ``RoundRobinWriter``.

    Overrides (the stock calls stay usable: ``extend``/``sample`` go through TorchRL's path):
    :meth:`add` writes the storage, the writer's cursor and the sampler directly instead of through
    the buffer's locks, transform and write-count bookkeeping; :meth:`sample_from` samples from the
    caller's uniform draws ``[K, B]`` (each agent's own stream, drawn in blocks) and may append a
    slot that rides along. ``prewritten``: the slot whose default priority
    :meth:`update_priority` already set, so the next :meth:`add` skips the sampler."""

    def __init__(self, num_agents: int, capacity: int, width: int, batch_size: int, sampler: Sampler) -> None:
        super().__init__(storage=StackedStorage(num_agents, capacity, width), sampler=sampler,
                         writer=RoundRobinWriter(), batch_size=int(batch_size), collate_fn=_rows)
        self.capacity = int(capacity)
        self.cursor = 0
        self.prewritten: int | None = None
        self.prioritized = not isinstance(sampler, BatchedUniformSampler)

    def __len__(self) -> int:
        return len(self.storage)

    def add(self, data: torch.Tensor) -> int:
        """Store one transition per agent (``data [K, width]``); returns its slot."""
        slot = self.cursor
        self.storage.set(slot, data)
        self.cursor = (slot + 1) % self.capacity
        if self.prioritized and self.prewritten != slot:
            self.sampler.extend(slot)
        self.prewritten = None
        return slot

    def add_many(self, data: torch.Tensor) -> torch.Tensor:
        """Store ``n`` transitions per agent (``data [K, n, width]``, several rovers per agent) in
        the next ``n`` slots, round robin; returns the slots ``[n]``."""
        n = data.shape[1]
        if n > self.capacity:
            raise HopperError(f"replay.size {self.capacity} is smaller than one step's {n} transitions")
        slots = (self.cursor + torch.arange(n)) % self.capacity
        self.storage.set(slots, data)
        self.cursor = (self.cursor + n) % self.capacity
        if self.prioritized:
            self.sampler.extend(slots)
        self.prewritten = None
        return slots

    def sample_from(self, uniform: torch.Tensor, extra_slot: int | None = None
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """``(index [K, B], rows [K, B (+1), width], importance weights [K, B] or None)``."""
        index, info = self.sampler.sample_from_uniform(uniform, len(self))
        at = index if extra_slot is None else torch.cat([index, index.new_full((len(index), 1), extra_slot)], 1)
        return index, self.storage.get(at), info.get("priority_weight")

    def update_priority(self, index: torch.Tensor, priority: torch.Tensor) -> None:
        """New raw priorities ``[K, n]`` at ``index``, and the default priority of the slot the next
        :meth:`add` writes (nothing samples in between, and the largest priority cannot change before
        it): one block refresh instead of a second one at that add."""
        self.sampler.update_priority(index, priority, then_extend=self.cursor)
        self.prewritten = self.cursor

    def state_dict(self) -> dict[str, Any]:
        return {"storage": self.storage.state_dict(), "sampler": self.sampler.state_dict(), "cursor": self.cursor}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.storage.load_state_dict(state_dict["storage"])
        self.sampler.load_state_dict(state_dict["sampler"])
        self.cursor = int(state_dict["cursor"])
        self.prewritten = None
