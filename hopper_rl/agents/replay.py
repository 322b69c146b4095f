"""Replay memories (``conf/replay``): uniform, or prioritized on TorchRL's C++ sum tree (Eq. 16-17).

Each part is built from TorchRL's own Hydra node (``replay.torchrl``: ``storage/lazy_tensor``,
``sampler/random`` or ``sampler/prioritized``, ``replay_buffer/tensordict``). There is no fallback:
if TorchRL's sum tree cannot load (an ABI mismatch between torch and torchrl), building the
prioritized memory raises instead of quietly sampling uniformly.
"""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import PrioritizedSampler

from hopper_rl.agents.nodes import build as nodes_build
from hopper_rl.agents.segment_sampler import SAMPLINGS
from hopper_rl.errors import HopperError


def make_replay(replay: Any, batch_size: int, seed: int | None = None) -> TensorDictReplayBuffer:
    """The replay memory, built from TorchRL's ``storage``, ``sampler`` and ``replay_buffer`` nodes
    in ``replay.torchrl`` (:mod:`hopper_rl.agents.nodes`); ``batch_size`` is ``agent.batch_size``.

    Settings are checked once, in :mod:`hopper_rl.train.inputs`; an unknown ``kind`` or
    ``sampling`` is still refused here, so a direct caller never gets a uniform memory by accident.
    ``replay.sampling=segments`` builds our :class:`SegmentPrioritizedSampler` on TorchRL's
    ``sampler/prioritized`` fields (TorchRL has no segment sampler), seeded by ``seed``."""
    if replay.kind not in ("uniform", "prioritized"):
        raise HopperError(f"replay.kind must be 'uniform' or 'prioritized', got {replay.kind!r}")
    sampling = replay.get("sampling", "independent") if replay.kind == "prioritized" else None
    if sampling not in (None, *SAMPLINGS):
        raise HopperError(f"replay.sampling must be one of {SAMPLINGS}, got {sampling!r}")
    nodes = replay.get("torchrl") or {}
    storage = nodes_build("storage", nodes.get("storage"), "replay.torchrl.storage")
    if sampling == "segments":
        generator = None if seed is None else torch.Generator().manual_seed(int(seed))
        sampler = nodes_build("sampler", nodes.get("sampler"), "replay.torchrl.sampler", schema="prioritized",
                              generator=generator)
    else:
        sampler = nodes_build("sampler", nodes.get("sampler"), "replay.torchrl.sampler")
    buffer = nodes_build("replay_buffer", nodes.get("replay_buffer"), "replay.torchrl.replay_buffer",
                         storage=storage, sampler=sampler, batch_size=int(batch_size))
    if is_prioritized(buffer) != (replay.kind == "prioritized"):  # e.g. replay.torchrl.sampler set by hand
        raise HopperError(f"replay.kind={replay.kind} but replay.torchrl.sampler builds {type(sampler).__name__}")
    if seed is not None:
        buffer.set_rng(torch.Generator().manual_seed(int(seed)))
    return buffer


def is_prioritized(buffer: TensorDictReplayBuffer) -> bool:
    return isinstance(buffer.sampler, PrioritizedSampler)


def anneal_beta(buffer: Any, replay: Any, frames: int, total_frames: int, samples: int | None = None) -> float:
    """The β of importance-sampling weights, set on ``buffer.sampler`` and returned.

    Linear in frames, ``beta`` -> ``beta_end`` over ``beta_anneal_frames`` (or the whole run); or,
    with ``replay.beta_increment`` set, the DQN tutorial's schedule in minibatches: ``beta`` plus
    ``beta_increment`` per minibatch drawn, this one included (``samples`` of them), up to
    ``beta_end`` (its ``Memory.sample`` raises β by 0.001 before each draw, up to 1:
    ``experiments/screens/tutorial.md``)."""
    increment = getattr(replay, "beta_increment", None)
    if increment is not None:
        if samples is None:
            raise HopperError("replay.beta_increment needs the number of minibatches drawn (anneal_beta(samples=...))")
        beta = min(float(replay.beta_end), float(replay.beta) + float(increment) * int(samples))
    else:
        horizon = replay.beta_anneal_frames or total_frames
        frac = min(1.0, frames / max(1, int(horizon)))
        beta = float(replay.beta) + frac * (float(replay.beta_end) - float(replay.beta))
    buffer.sampler.beta = beta
    return beta
