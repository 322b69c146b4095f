"""K independent agents of the paper's family as stacked tensors: Q networks, replay memories and a
per-agent prioritized sampler, for :mod:`hopper_rl.train.vectorized` (many seeds in one process).

Why hand-batched, not TorchRL's ensembles: a K-agent update must cost about what a 1-agent update
costs. Measured on this machine (one core, the paper's 15-15 ReLU net): stacked weights
``[K, in, out]`` with ``torch.baddbmm``, plain autograd and one optimiser over the stacked weights
cost 646 us (K = 1), 675 us (K = 16), 1 254 us (K = 64) per update, while ``torch.func.vmap(grad)``
costs 2.1-2.5 ms for any K. The backward pass is now written by hand (:meth:`BatchedQNet.backward`),
which removes autograd's graph bookkeeping from every update; ``torch.compile`` of the update was
tried and is not used (torch 2.14's AOT autograd refuses the in-place update of weights that are
views of one flat parameter). TorchRL's ``ReplayBufferEnsemble`` / ``SamplerEnsemble`` hold one
buffer (and, prioritized, one C++ sum tree) per agent and sample them in a Python loop, i.e. K
sampler calls per learning step; ``benchmarks/vectorized.py`` measures that against
:class:`BatchedPrioritizedSampler`.

Independence: agent k's numbers only ever meet agent k's numbers. Every op here is either
elementwise or batched over the leading agent dimension (``baddbmm``, ``gather``, ``cumsum`` and
``searchsorted`` per row), the gradient is that of the *sum* of the agents' losses (so each
agent's gradient is exactly its own loss's gradient), and RMSProp / Adam / SGD are elementwise,
so one optimiser over the stacked weights is K optimisers. ``tests/test_vectorized.py`` checks it.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.modules import MLP
from torchrl.modules.models import DuelingMlpDQNet

from hopper_rl.agents.networks import ACTIVATIONS, PaperDuelingMlpDQNet
from hopper_rl.errors import HopperError

__all__ = ["BatchedPrioritizedSampler", "BatchedQNet", "BatchedReplay"]


# The backward pass through each activation, from its output h = act(z): d <- d * act'(z), in place.
_DERIVATIVES = {
    "relu": lambda d, h: d.masked_fill_(h <= 0, 0.0),
    "tanh": lambda d, h: d.mul_(1 - h * h),
    "elu": lambda d, h: d.mul_(torch.where(h > 0, 1.0, h + 1.0)),  # ELU(alpha=1): z <= 0 gives h = e^z - 1
}


def _linears(net: nn.Module) -> list[tuple[str, nn.Linear]]:
    return [(name, m) for name, m in net.named_modules() if isinstance(m, nn.Linear)]


class BatchedQNet(nn.Module):
    """K copies of :func:`hopper_rl.agents.make_qnet`'s network (TorchRL ``MLP``, ``DuelingMlpDQNet``
    or :class:`~hopper_rl.agents.networks.PaperDuelingMlpDQNet`), each with its own weights,
    evaluated together: ``x [K, B, in] -> [K, B, 4]``, with a hand-written backward pass.

    Built from the K single networks (so agent k starts with exactly the weights its own seed
    gives the single-seed loop) and exported back to their ``state_dict`` format
    (:meth:`state_dict_of`), so a job's ``checkpoint.pt`` loads into ``make_qnet`` like any other.
    The dueling head's advantage (4) and value (1) layers are stored as one ``[K, h, 5]`` layer, and
    since either combination of A and V is linear, the forward pass runs one effective ``[K, h, 4]``
    layer (:meth:`refresh`): one ``baddbmm`` and no combining step (equal to TorchRL's networks up
    to float rounding; tested).

    Why a hand-written backward (:meth:`forward_cached` + :meth:`backward`) instead of autograd:
    at one agent, the update of this 8-15-15-5 network is a few dozen tiny ops, and autograd's
    graph recording and engine cost more than the arithmetic (measured: ``run_backward`` alone
    was ~0.3 ms of a ~1.8 ms frame). The gradient is three ``bmm`` and two sums per layer, written
    straight into the flat gradient the optimiser reads; ``tests/test_vectorized.py`` checks the
    whole update against TorchRL's ``DQNLoss`` + ``torch.optim`` per agent."""

    def __init__(self, nets: list[nn.Module], activation: str) -> None:
        super().__init__()
        if not nets:
            raise HopperError("a vectorised group needs at least one agent")
        first = nets[0]
        if isinstance(first, DuelingMlpDQNet):
            self.form = "paper" if isinstance(first, PaperDuelingMlpDQNet) else "mean"
            hidden = [_linears(n.features) for n in nets]
            heads = [(_linears(n.advantage), _linears(n.value)) for n in nets]
            if any(len(a) != 1 or len(v) != 1 for a, v in heads):
                raise HopperError("vectorised dueling networks need single-layer value and advantage heads")
            self.keys = [[f"features.{name}" for name, _ in hidden[0]], ["advantage.0", "value.0"]]
        elif isinstance(first, MLP):
            self.form = "plain"
            layers = [_linears(n) for n in nets]
            hidden = [lay[:-1] for lay in layers]
            heads = [([lay[-1]], []) for lay in layers]
            self.keys = [[name for name, _ in hidden[0]], [layers[0][-1][0]]]
        else:
            raise HopperError(f"hydra/launcher=vectorized supports MLP and dueling Q networks, "
                              f"not {type(first).__name__}")
        if any(m.bias is None for h, (a, v) in zip(hidden, heads, strict=True) for _, m in h + a + v):
            raise HopperError("hydra/launcher=vectorized needs biases in every layer (agent.bias=true)")
        if len({tuple(tuple(m.weight.shape) for _, m in h) for h in hidden}) != 1:
            raise HopperError("the agents of one vectorised group need the same network shape "
                              f"(got hidden layers {sorted({tuple(m.out_features for _, m in h) for h in hidden})}); "
                              "with agent.layers_per_levels, maps spanning different numbers of height "
                              "levels must run as separate sweeps")
        if activation not in _DERIVATIVES:
            raise HopperError(f"hydra/launcher=vectorized supports agent.activation in {sorted(_DERIVATIVES)}, "
                              f"not {activation!r}")
        self.act = ACTIVATIONS[activation]()
        self.derivative = _DERIVATIVES[activation]
        pieces: list[torch.Tensor] = []
        for i in range(len(hidden[0])):
            pieces.append(torch.stack([h[i][1].weight.detach().T for h in hidden]))
            pieces.append(torch.stack([h[i][1].bias.detach()[None] for h in hidden]))
        pieces.append(torch.stack([torch.cat([m.weight.detach().T for _, m in a + v], dim=1) for a, v in heads]))
        pieces.append(torch.stack([torch.cat([m.bias.detach() for _, m in a + v])[None] for a, v in heads]))
        self.shapes = [p.shape for p in pieces]
        self.num_agents = len(nets)
        # One flat parameter, the layers' weights views into it and their gradients views into its
        # gradient: the optimiser updates one tensor (~5 ops instead of ~5 per layer tensor), and
        # :meth:`backward` writes each layer's gradient in place with ``out=``.
        self.flat = nn.Parameter(torch.cat([p.reshape(-1) for p in pieces]))
        self.flat.grad = torch.zeros_like(self.flat)
        weights = self.split(self.flat.detach())
        grads = self.split(self.flat.grad)
        # No tensor the forward and backward passes touch requires grad (the weights are views of
        # ``flat.detach()``), so no autograd graph is recorded and no ``no_grad`` context is needed.
        self.layers = tuple(zip(weights[0::2], weights[1::2], strict=True))
        self.grads = tuple(zip(grads[0::2], grads[1::2], strict=True))
        # Both dueling combinations are linear in the last layer's outputs [A (4), V (1)]:
        # Q = out @ mix, mix = [I - 1/4; 1] (DuelingMlpDQNet's V + A - mean A) or [I; 1]
        # (PaperDuelingMlpDQNet's V + A). So the forward pass uses one effective last layer
        # (W @ mix, b @ mix), recomputed by :meth:`refresh` whenever the weights change, instead
        # of slicing and combining after every forward (four ops per forward, three per frame).
        w, b = self.layers[-1]
        if self.form == "plain":
            self.mix, self.head = None, (w, b)
        else:
            actions = w.shape[-1] - 1
            eye = torch.eye(actions)
            self.mix = torch.cat([eye - 1.0 / actions if self.form == "mean" else eye, torch.ones(1, actions)])
            self.head = (torch.empty(*w.shape[:-1], actions), torch.empty(*b.shape[:-1], actions))
            self.refresh()

    def refresh(self) -> None:
        """Recompute the effective last layer from the weights: call after every change of
        :attr:`flat` (an optimiser step, :meth:`copy_`)."""
        if self.mix is not None:
            (w, b), (w_eff, b_eff) = self.layers[-1], self.head
            torch.matmul(w, self.mix, out=w_eff)
            torch.matmul(b, self.mix, out=b_eff)

    def copy_(self, other: BatchedQNet) -> BatchedQNet:
        """Take ``other``'s weights (a target network's hard update)."""
        self.flat.detach().copy_(other.flat.detach())
        self.refresh()
        return self

    def split(self, flat: torch.Tensor) -> list[torch.Tensor]:
        """Views of a flat tensor laid out like :attr:`flat` (weights, gradients, optimiser state):
        ``[K, in, out]`` weights and ``[K, 1, out]`` biases, layer by layer."""
        out, at = [], 0
        for shape in self.shapes:
            n = shape.numel()
            out.append(flat[at: at + n].view(shape))
            at += n
        return out

    def forward_cached(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """``(Q [K, B, 4], inputs of every layer)``: what :meth:`backward` needs."""
        inputs = [x]
        h = x
        for w, b in self.layers[:-1]:
            h = self.act(torch.baddbmm(b, h, w))
            inputs.append(h)
        return torch.baddbmm(self.head[1], h, self.head[0]), inputs

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``Q [K, B, 4]`` without keeping the layers' inputs (acting, TD targets)."""
        for w, b in self.layers[:-1]:
            x = self.act(torch.baddbmm(b, x, w))
        return torch.baddbmm(self.head[1], x, self.head[0])

    def backward(self, inputs: list[torch.Tensor], d_q: torch.Tensor) -> None:
        """Write the gradient of a loss into :attr:`flat`'s ``.grad`` (replacing what was there):
        ``d_q [K, n, 4]`` is the loss's derivative with respect to the Q values of the first ``n``
        rows of the :meth:`forward_cached` call that returned ``inputs``."""
        n = d_q.shape[1]
        # dueling: Q = out @ mix, so d out = d Q @ mix^T (d Q_j / d A_i = [i = j] - 1/4 in the mean
        # form, [i = j] in the paper's; d Q_j / d V = 1)
        d = d_q if self.mix is None else torch.matmul(d_q, self.mix.T)
        for i in range(len(self.layers) - 1, -1, -1):
            x = inputs[i][:, :n]
            w_grad, b_grad = self.grads[i]
            torch.bmm(x.transpose(1, 2), d, out=w_grad)
            torch.sum(d, 1, keepdim=True, out=b_grad)
            if i:
                d = self.derivative(torch.bmm(d, self.layers[i][0].transpose(1, 2)), x)

    def tensors_of(self, k: int, flat: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Agent k's slices of ``flat`` (default: the weights; or e.g. optimiser state laid out
        like them) under the single network's ``state_dict`` keys."""
        parts = self.split(self.flat.detach() if flat is None else flat)
        ws, bs = parts[0::2], parts[1::2]
        out: dict[str, torch.Tensor] = {}
        for name, w, b in zip(self.keys[0], ws[:-1], bs[:-1], strict=True):
            out[f"{name}.weight"], out[f"{name}.bias"] = w[k].T.clone(), b[k, 0].clone()
        w, b = ws[-1][k], bs[-1][k, 0]
        if self.form != "plain":
            out["advantage.0.weight"], out["advantage.0.bias"] = w[:, :-1].T.clone(), b[:-1].clone()
            out["value.0.weight"], out["value.0.bias"] = w[:, -1:].T.clone(), b[-1:].clone()
        else:
            out[f"{self.keys[1][0]}.weight"], out[f"{self.keys[1][0]}.bias"] = w.T.clone(), b.clone()
        return out

    def state_dict_of(self, k: int) -> dict[str, torch.Tensor]:
        """Agent k's network as the single network's ``state_dict`` (loads into ``make_qnet``)."""
        return self.tensors_of(k)


class BatchedReplay:
    """K replay memories of ``capacity`` transitions each, one row per agent, written in lockstep
    (every agent stores one transition per frame, so one write cursor serves all).

    A transition is one row of ``2 * obs_dim + 4`` floats (:meth:`rows`): observation, action,
    reward, next observation, next cell (the caller's cell index, exact as a float below 2**24:
    what a table of target values is looked up by) and discount ``γ (1 - terminated)``. A
    minibatch for all K agents is then one gather (separate tensors per field cost one gather
    each, plus observation look-ups), and since a move's row depends only on the cell and the
    action, callers can build every row once and store one per frame (:meth:`store`). ``sampler``
    is a :class:`BatchedPrioritizedSampler` or ``None`` (uniform), so
    :func:`hopper_rl.agents.anneal_beta` works on this object as on a TorchRL buffer."""

    def __init__(self, num_agents: int, capacity: int, obs_dim: int, batch_size: int,
                 sampler: BatchedPrioritizedSampler | None = None) -> None:
        self.capacity, self.batch_size, self.sampler = int(capacity), int(batch_size), sampler
        self.obs_dim = d = int(obs_dim)
        self.width = 2 * d + 4
        self.action_column, self.next_obs_columns = d, slice(d + 2, 2 * d + 2)
        self.data = torch.zeros(num_agents, self.capacity, self.width)
        self.cursor = 0
        self.size = 0
        self.prewritten: int | None = None  # the slot whose priority update_priority already wrote

    def __len__(self) -> int:
        return self.size

    def rows(self, obs: torch.Tensor, action: torch.Tensor, reward: torch.Tensor, next_obs: torch.Tensor,
             next_cell: torch.Tensor, discount: torch.Tensor) -> torch.Tensor:
        """Transitions as rows ``[n, width]``: ``obs``/``next_obs`` ``[n, D]``, the rest ``[n]``."""
        columns = [obs, action[:, None], reward[:, None], next_obs, next_cell[:, None], discount[:, None]]
        return torch.cat([c.to(torch.float32) for c in columns], 1)

    def view(self, rows: torch.Tensor) -> dict[str, torch.Tensor]:
        """The fields of rows ``[..., width]`` (views; ``action`` and ``next_cell`` as long)."""
        d = self.obs_dim
        return {"obs": rows[..., :d], "action": rows[..., d].long(), "reward": rows[..., d + 1],
                "next_obs": rows[..., self.next_obs_columns], "next_cell": rows[..., 2 * d + 2].long(),
                "discount": rows[..., -1]}

    def store(self, row: torch.Tensor) -> int:
        """Store one transition per agent (``row [K, width]``, from :meth:`rows`); returns the slot."""
        slot = self.cursor
        self.data[:, slot] = row
        self.cursor = (slot + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        if self.sampler is not None and self.prewritten != slot:
            self.sampler.extend(slot)
        self.prewritten = None
        return slot

    def update_priority(self, index: torch.Tensor, priority: torch.Tensor) -> None:
        """New raw priorities ``[K, n]`` at ``index`` (a learning step's |TD errors|), and the
        default priority of the slot the next :meth:`store` writes: nothing samples in between and
        the largest priority cannot change before it, so that is what the store would set, and
        writing it here costs one block refresh instead of a second one there."""
        self.sampler.update_priority(index, priority, then_extend=self.cursor)
        self.prewritten = self.cursor

    def sample(self, uniform: torch.Tensor, extra_slot: int | None = None
               ) -> tuple[torch.Tensor, dict[str, torch.Tensor], torch.Tensor | None]:
        """One minibatch per agent from ``uniform`` ``[K, B]`` draws in [0, 1) (each agent's own):
        ``(index [K, B], batch, importance weights [K, B] or None)``, ``batch`` as :meth:`view`
        gives it. With ``extra_slot``, the batch's fields have B + 1 rows, the last one that slot's
        transition (not a draw: not in ``index`` or the weights)."""
        if self.sampler is None:
            index = (uniform * self.size).long().clamp_(max=self.size - 1)
            weight = None
        else:
            index, info = self.sampler.sample_from_uniform(uniform, self.size)
            weight = info["priority_weight"]
        rows_at = index if extra_slot is None else torch.cat([index, index.new_full((len(index), 1), extra_slot)], 1)
        rows = self.data.gather(1, rows_at.unsqueeze(-1).expand(-1, -1, self.width))
        batch = self.view(rows)
        return index, batch, weight


class BatchedPrioritizedSampler(Sampler):
    """K independent prioritized samplers (Eq. 16-17), with TorchRL's ``PrioritizedSampler``
    semantics per agent: stored priority ``(p + eps) ** alpha``; new entries get the largest raw
    priority seen so far (1 before any update); ``P(i) = stored_i / sum``; importance weight
    ``(stored_i / min stored) ** -beta``.

    Why not TorchRL's: its sum tree is one C++ tree per buffer, so K agents cost K sampler calls
    per learning step (see the module docstring); there is no batched sum tree in TorchRL 0.15.
    This is the smallest batched replacement: priorities ``[K, blocks, block]`` with per-block sums
    and minima, recomputed exactly from the block whenever one of its entries changes (no running
    sums, so no drift). Sampling draws a block by the cumulative block sums, then an entry by the
    block's cumulative priorities: two ``searchsorted`` per minibatch for all K agents. Sums are
    float64 so the search meets float32 rounding only at the very last ulp; an index that lands
    past the written entries (an all-zero tail) is clamped back to the last written one, as
    TorchRL steps back over zero-priority leaves."""

    def __init__(self, num_agents: int, capacity: int, alpha: float, beta: float, eps: float = 1e-8,
                 block: int = 32, generators: list[torch.Generator] | None = None) -> None:
        if alpha < 0 or beta < 0:
            raise HopperError(f"replay.alpha and replay.beta must be >= 0, got {alpha}, {beta}")
        self.num_agents, self.capacity = int(num_agents), int(capacity)
        self.alpha, self.beta, self.eps = float(alpha), float(beta), float(eps)
        self.block = int(block)
        self.blocks = -(-self.capacity // self.block)
        self.generators = generators
        self._empty()

    # -- state ---------------------------------------------------------------------------------
    def _empty(self) -> None:
        k = self.num_agents
        self.priority = torch.zeros(k, self.blocks * self.block, dtype=torch.float64)
        self.block_sum = torch.zeros(k, self.blocks, dtype=torch.float64)
        self.block_min = torch.full((k, self.blocks), torch.inf, dtype=torch.float64)
        self.max_priority = torch.ones(k, dtype=torch.float64)  # raw; TorchRL's default before any update
        self.rows = torch.arange(k)
        self.first_block = self.rows[:, None] * self.blocks  # agent k's blocks start here in the flat view
        self.inf = torch.tensor(torch.inf, dtype=torch.float64)  # a tensor: no scalar wrapping per call

    def state_dict(self) -> dict[str, Any]:
        return {"priority": self.priority.clone(), "block_sum": self.block_sum.clone(),
                "block_min": self.block_min.clone(), "max_priority": self.max_priority.clone()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        for key in ("priority", "block_sum", "block_min", "max_priority"):
            getattr(self, key).copy_(state_dict[key])

    def dumps(self, path: Any) -> None:
        torch.save(self.state_dict(), path)

    def loads(self, path: Any) -> None:
        self.load_state_dict(torch.load(path, weights_only=True))

    @property
    def default_priority(self) -> torch.Tensor:
        return self.max_priority

    # -- writes ----------------------------------------------------------------------------------
    def _blocks_of(self, blk: torch.Tensor) -> torch.Tensor:
        """The entries of blocks ``blk [K, n]`` (agent k's own blocks): ``[K, n, block]``."""
        flat = (self.first_block + blk).reshape(-1)
        rows = self.priority.view(self.num_agents * self.blocks, self.block).index_select(0, flat)
        return rows.view(*blk.shape, self.block)

    def _refresh(self, index: torch.Tensor) -> None:
        """Recompute the sums and minima of the blocks holding ``index`` ([K, n] entry indices)."""
        blk = index // self.block
        rows = self._blocks_of(blk)
        written = torch.where(rows > 0, rows, self.inf)  # unwritten (zero) entries are no minimum
        # duplicate blocks in a row get the same value, so the scatter order does not matter
        self.block_sum.scatter_(1, blk, rows.sum(-1))
        self.block_min.scatter_(1, blk, written.amin(-1))

    def extend(self, index: int) -> None:
        """A new transition at slot ``index`` of every agent's memory: the default priority."""
        self.priority[:, index] = (self.default_priority + self.eps).pow(self.alpha)
        b = index // self.block
        rows = self.priority[:, b * self.block: (b + 1) * self.block]
        self.block_sum[:, b] = rows.sum(-1)
        self.block_min[:, b] = torch.where(rows > 0, rows, self.inf).amin(-1)

    def update_priority(self, index: torch.Tensor, priority: torch.Tensor, *, storage: Any = None,
                        then_extend: int | None = None) -> None:
        """Set raw priorities ``priority [K, n]`` at ``index [K, n]`` (agent k's row only). With
        ``then_extend``, then do what ``extend(then_extend)`` does (the default priority, i.e. the
        largest raw priority after this update, at that slot), in the same block refresh."""
        priority = priority.detach().to(torch.float64)
        self.max_priority = torch.maximum(self.max_priority, priority.amax(1))
        self.priority.scatter_(1, index, (priority + self.eps).pow(self.alpha))
        if then_extend is not None:  # after the scatter: a slot both sampled and next written ends as extend leaves it
            self.priority[:, then_extend] = (self.max_priority + self.eps).pow(self.alpha)
            index = torch.cat([index, index.new_full((self.num_agents, 1), then_extend)], 1)
        self._refresh(index)

    # -- sampling --------------------------------------------------------------------------------
    def sample_from_uniform(self, uniform: torch.Tensor, size: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Indices ``[K, B]`` drawn with probability ``stored_i / sum`` from ``uniform [K, B]`` in
        [0, 1), and their importance weights; ``size``: entries written so far."""
        if size <= 0:
            raise RuntimeError("cannot sample from an empty replay memory")
        cum_blocks = self.block_sum.cumsum(1)
        mass = uniform.double() * cum_blocks[:, -1:]  # float64 (converting first is cheaper than mixed-type mul)
        blk = torch.searchsorted(cum_blocks, mass, right=True).clamp_(max=self.blocks - 1)
        rest = mass - (cum_blocks - self.block_sum).gather(1, blk)  # the mass left inside block blk
        within = self._blocks_of(blk).cumsum(-1)  # [K, B, block]
        pos = torch.searchsorted(within, rest.unsqueeze(-1), right=True).squeeze(-1).clamp_(max=self.block - 1)
        index = torch.add(pos, blk, alpha=self.block).clamp_(max=size - 1)
        stored = self.priority.gather(1, index)
        p_min = self.block_min.amin(1, keepdim=True)
        return index, {"priority_weight": (stored / p_min).pow(-self.beta).float()}

    def sample(self, storage: Any, batch_size: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The ``Sampler`` interface: ``batch_size`` draws per agent from its own generator
        (``generators``, one per agent); ``storage`` only gives the number of entries written."""
        if self.generators is None:
            raise RuntimeError("BatchedPrioritizedSampler.sample needs one generator per agent")
        uniform = torch.stack([torch.rand(batch_size, generator=g) for g in self.generators])
        return self.sample_from_uniform(uniform, len(storage))
