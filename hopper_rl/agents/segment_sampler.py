"""Prioritized sampling by equal priority segments (Eq. 17, Fig. 8), as a TorchRL sampler.

The paper draws a minibatch of ``B`` by splitting the total priority ``P = Σ p_j^α`` into ``B``
equal segments ``[i P / B, (i + 1) P / B)`` and drawing one value uniformly inside each, then
looking it up in the sum tree (Fig. 8: segments [1-7], [8-14], ... of a total of 35, one draw per
segment). TorchRL's :class:`~torchrl.data.replay_buffers.samplers.PrioritizedSampler` draws the
``B`` values independently on ``[0, P)`` instead. Both give every index the marginal probability
``p_j^α / P`` per draw; the segments spread a batch over the priority mass (stratified), so a batch
holds fewer duplicates of high-priority transitions.

:class:`SegmentPrioritizedSampler` subclasses TorchRL's sampler and keeps all of its behaviour
(priorities ``(|δ| + eps)^α``, new transitions at the maximum priority, importance weights
``(p_j / p_min)^-β``, ``beta`` annealing, ``state_dict``) except the draw. TorchRL keeps its sum tree
private, so the sampler mirrors every priority update into its own pair of TorchRL's public segment
trees (``SumSegmentTreeFp32`` / ``MinSegmentTreeFp32``, the same C++ structures) and samples from
those; an update costs two extra tree writes (``benchmarks/segment_sampler.py`` measures it).
"""

from __future__ import annotations

from copy import deepcopy
from typing import Any

import torch
from torchrl.data.replay_buffers.samplers import MinSegmentTreeFp32, PrioritizedSampler, SumSegmentTreeFp32
from torchrl.data.replay_buffers.storages import Storage

from hopper_rl.agents.batched import BatchedPrioritizedSampler

SAMPLINGS = ("independent", "segments")


class SegmentPrioritizedSampler(PrioritizedSampler):
    """:class:`PrioritizedSampler` whose ``i``-th draw of a batch of ``B`` lies in the ``i``-th of
    ``B`` equal segments of the total priority (Eq. 17). ``generator`` seeds the draws (its state is
    part of :meth:`state_dict`); ``None`` uses torch's global generator. One-dimensional storages
    only (one transition per slot, as this project's replay memories)."""

    def __init__(self, max_capacity: int, alpha: float, beta: float, eps: float = 1e-8,
                 generator: torch.Generator | None = None, reduction: str = "max") -> None:
        super().__init__(max_capacity, alpha, beta, eps=eps, dtype=torch.float, reduction=reduction)
        self.capacity = int(max_capacity)
        self.priority_eps = float(eps)
        self.generator = generator
        self.sums = SumSegmentTreeFp32(self.capacity)
        self.mins = MinSegmentTreeFp32(self.capacity)

    @PrioritizedSampler.alpha.setter
    def alpha(self, value: float) -> None:
        # The mirrored trees hold (p + eps)^alpha; re-deriving them for a new alpha is not needed
        # by this project (alpha is fixed), so refuse instead of sampling from stale values.
        if value != self.alpha:
            raise ValueError("SegmentPrioritizedSampler does not support changing alpha")

    def _empty(self) -> None:
        # Sampler's abstract hook for ReplayBuffer.empty(): clear TorchRL's trees and ours.
        super()._empty()
        self.sums = SumSegmentTreeFp32(self.capacity)
        self.mins = MinSegmentTreeFp32(self.capacity)

    @torch.no_grad()
    def update_priority(self, index: int | torch.Tensor, priority: float | torch.Tensor, *,
                        storage: Storage | None = None) -> None:
        super().update_priority(index, priority, storage=storage)
        index = torch.as_tensor(index, dtype=torch.long)
        if index.ndim > 1:
            raise ValueError("SegmentPrioritizedSampler supports one-dimensional storages only")
        index = index.reshape(-1)
        priority = torch.as_tensor(priority).detach()
        if priority.numel() > 1:
            priority = priority.reshape(index.shape)
        else:
            priority = priority.reshape(()).expand(index.shape)
        valid = index >= 0  # TorchRL marks entries not to update with -1
        index, priority = index[valid], priority[valid]
        if index.numel() == 0:
            return
        values = torch.pow(priority + self.priority_eps, self.alpha).to(torch.float32).contiguous()
        self.sums[index] = values
        self.mins[index] = values

    def segment_masses(self, batch_size: int, total: float) -> torch.Tensor:
        """``(i + u_i) * total / batch_size`` for ``i = 0 .. B-1``, ``u_i ~ U[0, 1)``."""
        u = torch.rand(batch_size, generator=self.generator, dtype=torch.float64)
        return ((torch.arange(batch_size, dtype=torch.float64) + u) * (total / batch_size)).to(torch.float32)

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        n = len(storage)
        if n == 0:
            raise RuntimeError("Cannot sample from an empty storage.")
        p_sum, p_min = self.sums.query(0, n), self.mins.query(0, n)
        if p_sum <= 0 or p_min <= 0:
            raise RuntimeError(f"non-positive priority sum or minimum ({p_sum}, {p_min})")
        index = torch.as_tensor(self.sums.scan_lower_bound(self.segment_masses(batch_size, p_sum)))
        index = index.reshape(-1).clamp_max(n - 1)
        weight = torch.as_tensor(self.sums[index])
        zero = weight == 0  # rounding at a boundary can land on an empty slot: step back, as TorchRL does
        while zero.any():
            index = torch.where(zero, index - 1, index)
            if (index < 0).any():
                raise RuntimeError("Failed to find a suitable index")
            weight = torch.as_tensor(self.sums[index])
            zero = weight == 0
        # importance weights as TorchRL's: (p_i / p_min) ** -beta = (N P(i))^-beta / max_j (N P(j))^-beta
        return index, {"priority_weight": torch.pow(weight / p_min, -self.beta)}

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "segment_sums": deepcopy(self.sums), "segment_mins": deepcopy(self.mins),
                "segment_generator": None if self.generator is None else self.generator.get_state().clone()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        super().load_state_dict(state_dict)
        self.sums = deepcopy(state_dict["segment_sums"])
        self.mins = deepcopy(state_dict["segment_mins"])
        if state_dict["segment_generator"] is not None:
            if self.generator is None:
                self.generator = torch.Generator()
            self.generator.set_state(state_dict["segment_generator"])

    def dumps(self, path: Any) -> None:
        raise NotImplementedError("SegmentPrioritizedSampler is saved with state_dict(), not dumps()")

    def loads(self, path: Any) -> None:
        raise NotImplementedError("SegmentPrioritizedSampler is restored with load_state_dict(), not loads()")


class BatchedSegmentSampler(BatchedPrioritizedSampler):
    """:class:`~hopper_rl.agents.batched.BatchedPrioritizedSampler` (K agents' memories, the
    vectorised engine's) with Eq. 17's draw: agent k's ``i``-th of ``B`` draws lies in the ``i``-th
    of ``B`` equal segments of its own total priority, ``(i + u_ki) / B`` of it for ``u_ki`` in
    [0, 1). Everything else (priorities, new entries at the largest priority seen, importance
    weights, state dict) is the parent's, so only the draw differs from ``sampling=independent``;
    for the same uniforms it picks the indices :class:`SegmentPrioritizedSampler` picks."""

    def sample_from_uniform(self, uniform: torch.Tensor, size: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        b = uniform.shape[-1]
        segment = torch.arange(b, dtype=torch.float64)
        return super().sample_from_uniform((segment + uniform.to(torch.float64)) / b, size)
