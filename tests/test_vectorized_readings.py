"""Issue 11's readings in both engines: the learning cadence (``agent.learn_every``, ε per update or
per frame), Eq. 17's segment sampling for K agents (``replay.sampling=segments``) and stochastic
transitions (``env.slip``) in the vectorised engine, against the single-seed loop and the
single-agent parts."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from helpers import TINY, compose_cfg
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage

from hopper_rl.agents.segment_sampler import BatchedSegmentSampler, SegmentPrioritizedSampler
from hopper_rl.env import make_env
from hopper_rl.train.engine import Job, Rovers, check_supported, train, train_group
from hopper_rl.train.inputs import prepare

Z = 5.0  # standard errors of a binomial frequency


def _cfg(*overrides: str):
    return compose_cfg(*TINY, "collector.total_frames=1000", "eval.every_frames=500", "agent.learning_starts=200",
                       *overrides)


def _single(tmp_path, *overrides: str) -> tuple[dict, float]:
    cfg = _cfg(*overrides)
    summary = train(cfg, tmp_path / "single")
    return summary, torch.load(tmp_path / "single" / "checkpoint.pt", weights_only=True)["epsilon"]


def _vectorized(tmp_path, *overrides: str) -> tuple[dict, float]:
    cfg = _cfg(*overrides)
    summary = train_group([Job(cfg, tmp_path / "vec", "vec", prepare(cfg))])[0]
    return summary, torch.load(tmp_path / "vec" / "checkpoint.pt", weights_only=True)["epsilon"]


# -- learning cadence ---------------------------------------------------------------------------------
@pytest.mark.parametrize(("every", "per", "updates", "stepped"), [
    (1, "update", 801, 801),   # today: frames 200..1000 each learn once
    (5, "update", 161, 161),   # the tutorial's cadence: frames 200, 205, ..., 1000
    (5, "frame", 161, 801),    # ... with ε stepped per frame from frame 200: the same schedule in frames
    (7, "update", 114, 114),   # frames 203, 210, ..., 994
])
def test_learn_every_gives_the_exact_update_count_and_epsilon_in_both_engines(tmp_path, every, per, updates,
                                                                             stepped):
    overrides = (f"agent.learn_every={every}", f"agent.eps_anneal_per={per}", "agent.eps_anneal_steps=2000")
    single, eps_single = _single(tmp_path, *overrides)
    vec, eps_vec = _vectorized(tmp_path, *overrides)
    assert single["updates"] == vec["updates"] == updates
    assert updates == 1000 // every - 199 // every
    want = 1.0 - stepped * 0.9 / 2000  # eps_init - steps * (eps_init - eps_end) / eps_anneal_steps
    # float32 steps, as EGreedyModule takes them: 800 of them drift ~1e-5 from the closed form
    assert eps_single == pytest.approx(want, abs=1e-4) and eps_vec == pytest.approx(want, abs=1e-4)
    assert eps_single == pytest.approx(eps_vec, abs=1e-6)


def test_bad_cadence_settings_are_one_line_errors():
    from hopper_rl.errors import HopperError
    from hopper_rl.train.inputs import validate

    with pytest.raises(HopperError, match="agent.learn_every must be >= 1, got 0"):
        validate(_cfg("agent.learn_every=0"))
    with pytest.raises(HopperError, match="agent.eps_anneal_per must be one of"):
        validate(_cfg("agent.eps_anneal_per=episode"))


# -- Eq. 17's segments, K agents at once ----------------------------------------------------------------
@pytest.mark.parametrize("seed", range(4))
def test_batched_segment_sampler_picks_the_single_samplers_indices_for_the_same_uniforms(seed):
    rng = np.random.default_rng(seed)
    k, n, b, alpha, beta, eps = 5, 300, 32, 0.6, 0.4, 1e-6
    batched = BatchedSegmentSampler(k, n, alpha, beta, eps)
    singles, generators = [], []
    for slot in range(n):
        batched.extend(slot)
    raw = torch.as_tensor(rng.exponential(1.0, size=(k, n)) ** 2, dtype=torch.float32)
    batched.update_priority(torch.arange(n).expand(k, n), raw.double())
    storage = LazyTensorStorage(n)
    storage.set(torch.arange(n), TensorDict({"x": torch.zeros(n)}, [n]))
    for a in range(k):
        g = torch.Generator().manual_seed(100 * seed + a)
        s = SegmentPrioritizedSampler(n, alpha, beta, eps, generator=g)
        s.update_priority(torch.arange(n), raw[a])
        singles.append(s)
        generators.append(torch.Generator().manual_seed(100 * seed + a))
    same = total = 0
    for _ in range(50):
        uniform = torch.stack([torch.rand(b, generator=g, dtype=torch.float64) for g in generators])
        index, info = batched.sample_from_uniform(uniform, n)
        for a, s in enumerate(singles):
            want, want_info = s.sample(storage, b)
            same += int((index[a] == want).sum())
            total += b
            hit = index[a] == want
            assert torch.allclose(info["priority_weight"][a][hit], want_info["priority_weight"][hit].float(),
                                  rtol=1e-4)
        # Eq. 17: draw i of every agent lies in its i-th segment of that agent's total priority
        cum = batched.priority[:, :n].cumsum(1)
        lo, hi = cum.gather(1, index) - batched.priority.gather(1, index), cum.gather(1, index)
        seg = torch.arange(b, dtype=torch.float64) * cum[:, -1:] / b
        assert bool(((hi >= seg * (1 - 1e-9)) & (lo <= (seg + cum[:, -1:] / b) * (1 + 1e-9))).all())
    # float32 sums (TorchRL's tree) against float64 ones may part at a segment's very edge: rare
    assert same == total, (same, total)


def test_segments_in_the_vectorized_engine_differ_from_independent_draws_and_run(tmp_path):
    check_supported(_cfg("replay.sampling=segments"))
    a, _ = _vectorized(tmp_path / "a", "replay.sampling=segments")
    b, _ = _vectorized(tmp_path / "b")
    assert a["updates"] == b["updates"] == 801
    assert (tmp_path / "a" / "vec" / "summary.json").exists()
    rows = [(tmp_path / d / "vec" / "episodes.csv").read_text() for d in ("a", "b")]
    assert rows[0] != rows[1]  # another draw: other minibatches, other learning


# -- env.slip in the vectorised rovers --------------------------------------------------------------------
def test_vectorized_slip_rule_is_hopper_envs_rule():
    cfg = _cfg("env.slip=0.3")
    rv = Rovers([Job(cfg, None, "x", prepare(cfg))])
    action = torch.tensor([2])
    assert rv.executed(action, torch.tensor([[0.30, 0.0]])).item() == 2  # u >= slip: no slip
    # a slip: the other actions 3, 0, 1 (action + 1, 2, 3 mod 4) for the thirds of the second draw
    got = [rv.executed(action, torch.tensor([[0.29, u]])).item() for u in (0.0, 0.33, 0.34, 0.66, 0.67, 0.999)]
    assert got == [3, 3, 0, 0, 1, 1]


@pytest.mark.parametrize("seed", range(3))
def test_vectorized_slip_gives_hopper_envs_transition_statistics(seed):
    # From an interior cell of the 6x6 map whose four moves lead to four different cells: the
    # frequencies of each next cell, under HopperEnv's own draws and under the vectorised rovers'
    # (uniforms from a seeded generator), both within Z standard errors of (1 - p, p/3, p/3, p/3).
    slip, n = 0.3, 20000
    cfg = _cfg(f"env.slip={slip}")
    inputs = prepare(cfg)
    terrain = inputs.terrain
    env = make_env(cfg.env, terrain, seed=seed, num_envs=n)
    table = env.table
    cell = next(c for c in range(terrain.levels.size) if len(set(table.next_state[c].tolist())) == 4)
    for action in range(4):
        env.reset()
        env.state = torch.full((n,), cell, dtype=torch.int64)
        out = env.step(TensorDict({"action": torch.full((n,), action)}, [n]))
        cells = out.get("next").get("cell")
        env_next = torch.as_tensor(terrain.width * cells[:, 1] + cells[:, 0])
        rv = Rovers([Job(cfg, None, "x", inputs)])
        g = torch.Generator().manual_seed(seed)
        executed = rv.executed(torch.full((n,), action), torch.rand(n, 2, generator=g))
        rv_next = rv.next_state[torch.full((n,), cell), executed]
        for a2 in range(4):
            p = 1 - slip if a2 == action else slip / 3
            target = int(table.next_state[cell, a2])
            tol = Z * (p * (1 - p) / n) ** 0.5
            for got in (env_next, rv_next):
                assert abs(float((got == target).float().mean()) - p) < tol, (action, a2)


def test_slip_in_the_vectorized_engine_changes_the_run_and_keeps_the_others(tmp_path):
    a, _ = _vectorized(tmp_path / "a", "env.slip=0.3")
    b, _ = _vectorized(tmp_path / "b", "env.slip=0.0")
    c, _ = _vectorized(tmp_path / "c")
    strip = lambda s: {k: v for k, v in s.items() if k not in ("wall_seconds", "frames_per_second", "vectorized",  # noqa: E731
                                                              "first_success", "run_name")}
    assert strip(b) == strip(c)  # slip 0: the draws and results of before
    assert json.dumps(strip(a)) != json.dumps(strip(b))
