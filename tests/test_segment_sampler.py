"""Prioritized sampling by equal priority segments (Eq. 17, Fig. 8) against the paper's rule and
against TorchRL's independent prioritized draws.

Statistical checks: 5 standard errors of a multinomial frequency (the independent draws'; the
segment draws vary less), over several seeds."""

import numpy as np
import pytest
import torch
from helpers import compose_cfg
from tensordict import TensorDict
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import PrioritizedSampler

from hopper_rl.agents import anneal_beta, is_prioritized, make_replay
from hopper_rl.agents.segment_sampler import SegmentPrioritizedSampler
from hopper_rl.errors import HopperError
from hopper_rl.train.inputs import validate

Z = 5.0


def _replay(sampling: str, priorities, batch: int, seed: int, alpha: float = 1.0, eps: float = 0.0,
            beta: float = 0.4):
    cfg = compose_cfg("replay=prioritized", f"replay.sampling={sampling}", f"replay.alpha={alpha}",
                      f"replay.eps={eps}", f"replay.beta={beta}").replay
    rb = make_replay(cfg, batch_size=batch, seed=seed)
    p = torch.as_tensor(priorities, dtype=torch.float32)
    rb.extend(TensorDict({"x": torch.arange(len(p)), "td_error": p}, [len(p)]))
    return rb


def _in_segment(priorities, alpha, eps, index, batch) -> np.ndarray:
    """Whether draw i's index has priority mass overlapping the i-th of ``batch`` segments."""
    w = (np.asarray(priorities, dtype=np.float64) + eps) ** alpha
    hi = np.cumsum(w)
    lo = hi - w
    total = hi[-1]
    i = np.arange(batch)
    seg_lo, seg_hi = i * total / batch, (i + 1) * total / batch
    k = np.asarray(index)
    return (lo[k] < seg_hi * (1 + 1e-6)) & (hi[k] > seg_lo * (1 - 1e-6))


def test_fig8_rule_the_ith_draw_lands_in_the_ith_segment():
    # total 8, four segments of 2: [0,2) -> item 0; [2,4) -> item 0 or 1; [4,6) -> 2; [6,8) -> 3
    rb = _replay("segments", [3.0, 1.0, 2.0, 2.0], batch=4, seed=0)
    second = []
    for _ in range(500):
        idx = rb.sample()["index"].tolist()
        assert idx[0] == 0 and idx[2] == 2 and idx[3] == 3 and idx[1] in (0, 1)
        second.append(idx[1])
    assert 0.5 - Z * (0.25 / 500) ** 0.5 <= np.mean(second) <= 0.5 + Z * (0.25 / 500) ** 0.5


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_draw_lies_in_its_segment_for_random_priorities(seed):
    rng = np.random.default_rng(seed)
    pr = rng.exponential(1.0, size=200) ** 2
    rb = _replay("segments", pr, batch=32, seed=seed, alpha=0.6, eps=1e-6)
    for _ in range(200):
        assert _in_segment(pr, 0.6, 1e-6, rb.sample()["index"].numpy(), 32).all()
    # TorchRL's independent draws break the rule (so the check can tell them apart)
    ref = _replay("independent", pr, batch=32, seed=seed, alpha=0.6, eps=1e-6)
    assert not all(_in_segment(pr, 0.6, 1e-6, ref.sample()["index"].numpy(), 32).all() for _ in range(20))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_marginal_distribution_equals_torchrls(seed):
    pr = np.array([0.1, 1.0, 2.0, 3.0, 0.5, 4.0, 1.5, 0.2, 2.5, 1.0])
    alpha, eps, batch, rounds = 0.6, 1e-6, 32, 1500
    expected = (pr + eps) ** alpha / ((pr + eps) ** alpha).sum()
    draws = batch * rounds
    freq = {}
    for sampling in ("segments", "independent"):
        rb = _replay(sampling, pr, batch=batch, seed=seed, alpha=alpha, eps=eps)
        counts = np.zeros(len(pr))
        for _ in range(rounds):
            counts += np.bincount(rb.sample()["index"].numpy(), minlength=len(pr))
        freq[sampling] = counts / draws
    se = np.sqrt(expected * (1 - expected) / draws)
    assert np.all(np.abs(freq["independent"] - expected) <= Z * se)
    assert np.all(np.abs(freq["segments"] - expected) <= Z * se)
    assert np.all(np.abs(freq["segments"] - freq["independent"]) <= Z * np.sqrt(2) * se)


def test_importance_weights_are_torchrls():
    pr = [0.5, 1.0, 2.0, 4.0, 8.0]
    beta = 0.7
    seg = _replay("segments", pr, batch=64, seed=0, alpha=0.6, eps=1e-6, beta=beta)
    ref = _replay("independent", pr, batch=64, seed=0, alpha=0.6, eps=1e-6, beta=beta)
    a, b = seg.sample(), ref.sample()
    theirs = dict(zip(b["index"].tolist(), b["priority_weight"].tolist(), strict=True))
    w = (np.array(pr) + 1e-6) ** 0.6
    for i, weight in zip(a["index"].tolist(), a["priority_weight"].tolist(), strict=True):
        assert weight == pytest.approx((w[i] / w.min()) ** -beta, rel=1e-5)
        if i in theirs:
            assert weight == pytest.approx(theirs[i], rel=1e-6)
    # β annealing reaches the segment sampler's weights too
    cfg = compose_cfg("replay=prioritized", "replay.sampling=segments").replay
    assert anneal_beta(seg, cfg, 10, 10) == 1.0 and seg.sampler.beta == 1.0
    c = seg.sample()
    assert c["priority_weight"].tolist() == pytest.approx([w.min() / w[i] for i in c["index"].tolist()], rel=1e-5)


def test_td_error_updates_reach_the_segment_trees():
    rb = _replay("segments", [1.0, 1.0, 1.0, 1.0], batch=4, seed=0, alpha=1.0, eps=1e-9)  # eps: p_min > 0
    batch = rb.sample()
    batch["td_error"] = torch.tensor([0.0, 0.0, 0.0, 0.0])
    batch["td_error"][batch["index"] == 2] = 13.0
    rb.update_tensordict_priority(batch)
    sums = rb.sampler.sums
    sampled = set(batch["index"].tolist())
    want = {i: (13.0 if i == 2 else 0.0) if i in sampled else 1.0 for i in range(4)}
    assert [sums[i] for i in range(4)] == pytest.approx([want[i] for i in range(4)], abs=1e-6)
    assert sums.query(0, 4) == pytest.approx(sum(want.values()), abs=1e-6)
    # every priority set by hand: item 2 then takes the whole mass
    rb.update_priority(torch.arange(4), torch.tensor([0.0, 0.0, 13.0, 0.0]))
    assert sums.query(0, 4) == pytest.approx(13.0) and rb.sample()["index"].tolist() == [2, 2, 2, 2]  # P ~ 1 - 1e-9


def test_new_transitions_get_the_maximum_priority_as_in_torchrl():
    seg = _replay("segments", [5.0, 1.0], batch=2, seed=0, alpha=1.0, eps=0.0)
    seg.extend(TensorDict({"x": torch.tensor([7])}, [1]))  # no td_error: the max priority seen, 5
    assert seg.sampler.sums.query(0, 3) == pytest.approx(11.0)


def test_state_dict_round_trip_continues_the_same_draws():
    rb = _replay("segments", np.arange(1.0, 21.0), batch=8, seed=3, alpha=0.6, eps=1e-6)
    rb.sample()
    saved = rb.sampler.state_dict()
    ahead = [rb.sample()["index"].tolist() for _ in range(5)]
    other = _replay("segments", np.ones(20), batch=8, seed=99, alpha=0.6, eps=1e-6)  # other priorities, seed
    other.sampler.load_state_dict(saved)
    assert [other.sample()["index"].tolist() for _ in range(5)] == ahead


def test_defaults_and_validation():
    default = make_replay(compose_cfg().replay, batch_size=4, seed=0)
    # TorchRL's sampler/prioritized node in TorchRL's replay_buffer/tensordict node (the buffer
    # TensorDictPrioritizedReplayBuffer would build: the same sampler, sync)
    assert type(default) is TensorDictReplayBuffer and type(default.sampler) is PrioritizedSampler
    assert compose_cfg().replay.sampling == "independent"
    seg = make_replay(compose_cfg("replay.sampling=segments").replay, batch_size=4, seed=0)
    assert isinstance(seg.sampler, SegmentPrioritizedSampler)
    assert is_prioritized(default) and is_prioritized(seg)
    assert not is_prioritized(make_replay(compose_cfg("replay=uniform").replay, batch_size=4))
    with pytest.raises(HopperError, match="replay.sampling must be one of"):
        validate(compose_cfg("replay.sampling=stratified"))
    with pytest.raises(HopperError, match="replay.sampling=segments needs replay=prioritized"):
        validate(compose_cfg("replay=uniform", "+replay.sampling=segments"))
    with pytest.raises(HopperError, match="replay.sampling must be one of"):
        make_replay(compose_cfg("replay.sampling=stratified").replay, batch_size=4)
    with pytest.raises(ValueError, match="does not support changing alpha"):
        seg.sampler.alpha = 0.3
