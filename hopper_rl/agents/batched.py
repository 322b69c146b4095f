"""A prioritized sampler for K agents at once (Eq. 16-17): a TorchRL ``Sampler`` over a
per-agent batched sum structure, used by :class:`hopper_rl.agents.group.GroupReplayBuffer`.

Why not TorchRL's ``PrioritizedSampler`` per agent: its sum tree is one C++ tree per buffer, so
K agents cost K sampler calls per learning step (``ReplayBufferEnsemble`` / ``SamplerEnsemble``
sample K buffers in a Python loop); there is no batched sum tree in TorchRL 0.15.
``benchmarks/vectorized.py`` measures that against :class:`BatchedPrioritizedSampler`.

Independence: every op is batched over the leading agent dimension (``gather``, ``cumsum`` and
``searchsorted`` per row), so agent k's priorities only ever meet agent k's.
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data.replay_buffers.samplers import Sampler

from hopper_rl.errors import HopperError

__all__ = ["NEW_PRIORITIES", "BatchedPrioritizedSampler"]

NEW_PRIORITIES = ("seen", "tree")  # replay.new_priority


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
    TorchRL steps back over zero-priority leaves.

    Two readings of the public DQN tutorial's PER (``experiments/screens/tutorial.md``), off by
    default: ``clip`` caps ``p + eps`` before the power, stored ``min(p + eps, clip) ** alpha``
    (its ``abs_err_upper = 1``); ``new_priority="tree"`` gives a new entry the largest priority
    stored in the agent's memory now (which falls when high priorities are updated down), where
    ``"seen"`` (TorchRL's) gives the largest raw priority ever set. Both memories start a new entry
    at ``1`` before any update."""

    def __init__(self, num_agents: int, capacity: int, alpha: float, beta: float, eps: float = 1e-8,
                 block: int = 32, generators: list[torch.Generator] | None = None, clip: float | None = None,
                 new_priority: str = "seen") -> None:
        if alpha < 0 or beta < 0:
            raise HopperError(f"replay.alpha and replay.beta must be >= 0, got {alpha}, {beta}")
        if clip is not None and not clip > 0:
            raise HopperError(f"replay.priority_clip must be > 0 or null, got {clip}")
        if new_priority not in NEW_PRIORITIES:
            raise HopperError(f"replay.new_priority must be one of {NEW_PRIORITIES}, got {new_priority!r}")
        self.num_agents, self.capacity = int(num_agents), int(capacity)
        self.alpha, self.beta, self.eps = float(alpha), float(beta), float(eps)
        self.clip = None if clip is None else float(clip)
        self.tree_max = new_priority == "tree"  # then block maxima are kept too (one more reduction per refresh)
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
        if self.tree_max:
            self.block_max = torch.zeros(k, self.blocks, dtype=torch.float64)
        self.max_priority = torch.ones(k, dtype=torch.float64)  # raw; TorchRL's default before any update
        self.rows = torch.arange(k)
        self.first_block = self.rows[:, None] * self.blocks  # agent k's blocks start here in the flat view
        self.inf = torch.tensor(torch.inf, dtype=torch.float64)  # a tensor: no scalar wrapping per call

    def _state_keys(self) -> tuple[str, ...]:
        return ("priority", "block_sum", "block_min", "max_priority") + (("block_max",) if self.tree_max else ())

    def state_dict(self) -> dict[str, Any]:
        return {key: getattr(self, key).clone() for key in self._state_keys()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        for key in self._state_keys():
            getattr(self, key).copy_(state_dict[key])

    def dumps(self, path: Any) -> None:
        torch.save(self.state_dict(), path)

    def loads(self, path: Any) -> None:
        self.load_state_dict(torch.load(path, weights_only=True))

    @property
    def default_priority(self) -> torch.Tensor:
        return self.max_priority

    def stored(self, raw: torch.Tensor) -> torch.Tensor:
        """What the memory holds for raw priorities ``raw``: ``(raw + eps) ** alpha``, with ``clip``
        ``min(raw + eps, clip) ** alpha``."""
        p = raw + self.eps
        return (p if self.clip is None else p.clamp(max=self.clip)).pow(self.alpha)

    def new_entry(self) -> torch.Tensor:
        """The stored priority ``[K]`` of a new transition: from the largest raw priority seen
        (``seen``), or the largest stored now (``tree``; from the raw default before any entry)."""
        if self.tree_max:
            now = self.block_max.amax(1)
            return torch.where(now > 0, now, self.stored(self.max_priority))
        return self.stored(self.default_priority)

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
        if self.tree_max:
            self.block_max.scatter_(1, blk, rows.amax(-1))

    def extend(self, index: int | torch.Tensor) -> None:
        """A new transition at slot ``index`` of every agent's memory (or at each of the slots
        ``index [n]``): the default priority (:meth:`new_entry`; ``tree``: over the memory before
        the slot is overwritten, as the tutorial's ``Memory.store``)."""
        if isinstance(index, torch.Tensor):
            self.priority[:, index] = self.new_entry()[:, None]
            self._refresh(index.expand(self.num_agents, -1))
            return
        self.priority[:, index] = self.new_entry()
        b = index // self.block
        rows = self.priority[:, b * self.block: (b + 1) * self.block]
        self.block_sum[:, b] = rows.sum(-1)
        self.block_min[:, b] = torch.where(rows > 0, rows, self.inf).amin(-1)
        if self.tree_max:
            self.block_max[:, b] = rows.amax(-1)

    def update_priority(self, index: torch.Tensor, priority: torch.Tensor, *, storage: Any = None,
                        then_extend: int | None = None) -> None:
        """Set raw priorities ``priority [K, n]`` at ``index [K, n]`` (agent k's row only). With
        ``then_extend``, then do what ``extend(then_extend)`` does (the default priority, i.e. the
        largest raw priority after this update, at that slot), in the same block refresh."""
        priority = priority.detach().to(torch.float64)
        self.max_priority = torch.maximum(self.max_priority, priority.amax(1))
        self.priority.scatter_(1, index, self.stored(priority))
        if then_extend is not None and self.tree_max:  # the new entry reads the refreshed block maxima
            self._refresh(index)
            self.extend(then_extend)
            return
        if then_extend is not None:  # after the scatter: a slot both sampled and next written ends as extend leaves it
            self.priority[:, then_extend] = self.new_entry()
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
