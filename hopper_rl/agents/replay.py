"""Replay memories (``conf/replay``): uniform, or prioritized on TorchRL's C++ sum tree (Eq. 16-17).

There is no fallback: if TorchRL's sum tree cannot load (an ABI mismatch between torch and
torchrl), building the prioritized memory raises instead of quietly sampling uniformly.
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data import LazyTensorStorage, TensorDictPrioritizedReplayBuffer, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import PrioritizedSampler

from hopper_rl.agents.segment_sampler import SAMPLINGS, SegmentPrioritizedSampler
from hopper_rl.errors import HopperError

PRIORITY_KEY = "td_error"


def replay_keys(reward_key: str = "reward", with_cell: bool = False) -> list:
    """The keys a transition needs for learning: the collector writes ~15 per frame (actor values,
    trajectory ids, flags of both steps), and storing and sampling all of them cost a third of the
    replay's time per frame. ``cell`` only for the duplicate weights of a Q table."""
    keys: list = ["observation", "action", ("next", "observation"), ("next", reward_key),
                  ("next", "terminated"), ("next", "done")]
    return keys + ["cell"] if with_cell else keys


def make_replay(replay: Any, batch_size: int, seed: int | None = None) -> TensorDictReplayBuffer:
    """Settings are checked once, in :mod:`hopper_rl.train.inputs`; an unknown ``kind`` is still
    refused here, so a direct caller never gets a uniform memory by accident."""
    storage = LazyTensorStorage(int(replay.size))
    if replay.kind == "uniform":
        buffer = TensorDictReplayBuffer(storage=storage, batch_size=batch_size)
    elif replay.kind == "prioritized":
        sampling = replay.get("sampling", "independent")
        if sampling == "independent":  # TorchRL's: B independent draws on the total priority
            buffer = TensorDictPrioritizedReplayBuffer(
                alpha=float(replay.alpha), beta=float(replay.beta), eps=float(replay.eps),
                storage=storage, batch_size=batch_size, priority_key=PRIORITY_KEY,
            )
        elif sampling == "segments":  # Eq. 17: one draw in each of B equal priority segments
            sampler = SegmentPrioritizedSampler(
                int(replay.size), float(replay.alpha), float(replay.beta), float(replay.eps),
                generator=None if seed is None else torch.Generator().manual_seed(int(seed)),
            )
            buffer = TensorDictReplayBuffer(storage=storage, sampler=sampler, batch_size=batch_size,
                                            priority_key=PRIORITY_KEY)
        else:
            raise HopperError(f"replay.sampling must be one of {SAMPLINGS}, got {sampling!r}")
    else:
        raise HopperError(f"replay.kind must be 'uniform' or 'prioritized', got {replay.kind!r}")
    if seed is not None:
        buffer.set_rng(torch.Generator().manual_seed(int(seed)))
    return buffer


def is_prioritized(buffer: TensorDictReplayBuffer) -> bool:
    return isinstance(buffer.sampler, PrioritizedSampler)


def anneal_beta(buffer: TensorDictReplayBuffer, replay: Any, frames: int, total_frames: int) -> float:
    """Linear β schedule for importance-sampling weights: ``beta`` -> ``beta_end``."""
    horizon = replay.beta_anneal_frames or total_frames
    frac = min(1.0, frames / max(1, int(horizon)))
    beta = float(replay.beta) + frac * (float(replay.beta_end) - float(replay.beta))
    buffer.sampler.beta = beta
    return beta
