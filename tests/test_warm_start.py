"""Issue 11 §1 and §3: both gaps to the oracle (min energy and γ-discounted) in every summary, and
the warm start ``agent.init=PATH`` from a run's checkpoint (network and target) in both engines."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import TINY, compose_cfg

from hopper_rl.agents import make_qnet
from hopper_rl.agents.networks import QTable
from hopper_rl.agents.warm_start import target_state_of
from hopper_rl.env import make_env
from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.env.rules import Rewards
from hopper_rl.errors import HopperError
from hopper_rl.oracle import solve
from hopper_rl.terrain import Terrain
from hopper_rl.train.engine import Job, train, train_group
from hopper_rl.train.evaluation import gaps, greedy_q_table, greedy_rollout
from hopper_rl.train.inputs import prepare

UP, DOWN, LEFT, RIGHT = range(4)
# Two routes from (0, 0) to the goal (2, 0): over the bump (hop -0.1, roll -0.05: 2 steps, energy
# 0.15) or around it (4 walks, energy 0). With γ = 0.9 the discounted optimum is the bump:
# -0.1 + 0.9 (-0.05 + 10) = 8.855 against 0.9^3 * 10 = 7.29 around; the min-energy path goes around.
BUMP = np.array([[0, 1, 0], [0, 0, 0]])
GAMMA, CAP = 0.9, 10


def _greedy(policy: dict[tuple[int, int], int]):
    env = HopperEnv(Terrain(BUMP, (0, 0), (2, 0)), rewards=Rewards(), observation="index", max_steps=CAP)
    table = QTable(6)
    with torch.no_grad():
        for (x, y), a in policy.items():
            table.q[y * 3 + x, a] = 1.0
    return greedy_rollout(greedy_q_table(table, env), env, GAMMA)


def test_the_oracle_optima_of_the_bump_map():
    plan = solve(Terrain(BUMP, (0, 0), (2, 0)), Rewards(), GAMMA)
    assert (plan.min_energy.energy, plan.min_energy.steps) == (0.0, 4)
    assert plan.discounted.value == pytest.approx(8.855, abs=1e-12)
    assert plan.discounted.path == [(0, 0), (1, 0), (2, 0)]


LOOP_WITH_HOP = -0.145 * (1 - 0.81 ** 5) / (1 - 0.81)  # (-0.1, -0.05) repeated over the 10-step cap


@pytest.mark.parametrize("policy,energy_gap,episode_return", [
    ({(0, 0): RIGHT, (1, 0): RIGHT}, 0.15, 8.855),  # the discounted optimum: not min-energy
    ({(0, 0): DOWN, (0, 1): RIGHT, (1, 1): RIGHT, (2, 1): UP}, 0.0, 7.29),  # min energy, discounted 1.565 short
    ({(0, 0): DOWN, (0, 1): UP}, None, 0.0),  # a loop of walks: worth 0 for ever
    ({(0, 0): RIGHT, (1, 0): LEFT}, None, LOOP_WITH_HOP),  # a loop that hops and rolls each round
])
def test_both_gaps_exact_on_a_small_map(policy, energy_gap, episode_return):
    g = _greedy(policy)
    assert g.episode_return == pytest.approx(episode_return, abs=1e-12)
    got = gaps(g, 0.0, 8.855)
    assert got["energy"] == energy_gap
    assert got["discounted"] == pytest.approx(8.855 - episode_return, abs=1e-12)


def test_a_loops_path_return_stops_at_the_revisit_its_episode_return_goes_round():
    g = _greedy({(0, 0): RIGHT, (1, 0): LEFT})
    assert g.path == [(0, 0), (1, 0), (0, 0)]
    assert g.discounted_return == pytest.approx(-0.145)
    assert g.episode_return == pytest.approx(-0.145 * (1 + 0.81 + 0.81 ** 2 + 0.81 ** 3 + 0.81 ** 4))


# -- both engines write both gaps -----------------------------------------------------------------
FRAMES = ["collector.total_frames=1500", "eval.every_frames=500", "agent.learning_starts=100"]


def _job(run_dir: Path, *overrides: str) -> Job:
    cfg = compose_cfg(*TINY, *FRAMES, *overrides)
    return Job(cfg, run_dir, run_dir.name, prepare(cfg))


def _rescored(run_dir: Path) -> dict:
    """The checkpoint's network rolled out again and scored against the oracle, independently of
    the summary code."""
    ckpt = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    cfg = compose_cfg(*TINY)
    job = prepare(cfg)
    env = make_env(cfg.env, job.terrain)
    qnet = make_qnet(cfg.agent, env.observations.shape[1])
    qnet.load_state_dict(ckpt["qnet"])
    g = greedy_rollout(greedy_q_table(qnet, env), env, float(cfg.agent.gamma))
    plan = solve(job.terrain, Rewards(), float(cfg.agent.gamma))
    return {"energy": None if g.energy is None else round(g.energy - plan.min_energy.energy, 9),
            "discounted": plan.discounted.value - g.episode_return}


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> list[Path]:
    """Two vectorised runs (1 401 updates: the target, last copied at update 1 200, is not the net)."""
    d = tmp_path_factory.mktemp("source")
    jobs = [_job(d / f"seed{s}", f"seed={s}") for s in (0, 1)]
    train_group(jobs)
    return [j.run_dir for j in jobs]


def test_both_engines_write_both_gaps(source, tmp_path):
    single = tmp_path / "single"
    train(compose_cfg(*TINY, *FRAMES, "seed=3"), single)
    for run_dir in (*source, single):
        s = json.loads((run_dir / "summary.json").read_text())
        want = _rescored(run_dir)
        assert s["gaps"]["energy"] == want["energy"]
        assert s["gaps"]["discounted"] == pytest.approx(want["discounted"], abs=1e-9)
        assert s["gaps"]["discounted"] == pytest.approx(
            s["oracle"]["discounted_optimum"] - s["greedy"]["episode_return"], abs=1e-9)


# -- warm start ------------------------------------------------------------------------------------
NO_LEARNING = ["collector.total_frames=50", "eval.every_frames=50", "agent.learning_starts=1000"]


def _first_eval(run_dir: Path) -> dict:
    with (run_dir / "evals.csv").open() as f:
        return next(csv.DictReader(f))


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_vectorised_warm_start_loads_each_agents_network_and_target(source, tmp_path):
    # seeds 5 and 6, each from its own source checkpoint, in one group (agent.init is per agent);
    # no learning in 50 frames, so the networks saved at the end are the ones loaded
    jobs = [_job(tmp_path / f"warm{i}", f"seed={5 + i}", *NO_LEARNING, f"+agent.init={src / 'checkpoint.pt'}")
            for i, src in enumerate(source)]
    train_group(jobs)
    for job, src in zip(jobs, source, strict=True):
        before = torch.load(src / "checkpoint.pt", weights_only=True)
        after = torch.load(job.run_dir / "checkpoint.pt", weights_only=True)
        assert not _same(before["qnet"], before["target"])  # so the target test below can fail
        assert _same(after["qnet"], before["qnet"]) and _same(after["target"], before["target"])
        greedy = json.loads((src / "summary.json").read_text())["greedy"]
        assert json.loads(_first_eval(job.run_dir)["path"]) == greedy["path"]


def test_single_seed_warm_start_from_a_vectorised_checkpoint(source, tmp_path):
    src = source[1]
    train(compose_cfg(*TINY, *FRAMES, *NO_LEARNING, "seed=9", f"+agent.init={src / 'checkpoint.pt'}"), tmp_path)
    before = torch.load(src / "checkpoint.pt", weights_only=True)
    after = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert _same(after["qnet"], before["qnet"])
    assert _same(target_state_of(after["target"], after["qnet"]), before["target"])
    greedy = json.loads((src / "summary.json").read_text())["greedy"]
    assert json.loads(_first_eval(tmp_path)["path"]) == greedy["path"]


def test_warm_start_refuses_the_replay_memory_and_a_missing_checkpoint(source, tmp_path):
    ckpt = source[0] / "checkpoint.pt"
    with pytest.raises(HopperError, match=r"^agent.init_replay is not supported") as e:
        train_group([_job(tmp_path / "a", *NO_LEARNING, f"+agent.init={ckpt}", "+agent.init_replay=true")])
    assert "\n" not in str(e.value)
    with pytest.raises(HopperError, match="agent.init_replay is not supported"):
        train(compose_cfg(*TINY, *NO_LEARNING, f"+agent.init={ckpt}", "+agent.init_replay=true"), tmp_path / "b")
    with pytest.raises(HopperError, match="agent.init: checkpoint not found"):
        train_group([_job(tmp_path / "c", *NO_LEARNING, f"+agent.init={tmp_path / 'none.pt'}")])


def test_evaluate_cli_takes_an_experiments_terrain(source):
    # +exp=perturb4pct sets the terrain: the checkpoint (trained on the tiny map) is scored on B + 4 %,
    # whose min-energy optimum costs 0.55 (0.40 on B), not on its own map
    from conftest import run_module

    r = run_module("hopper_rl.evaluate", f"checkpoint={source[0] / 'checkpoint.pt'}", "+exp=perturb4pct")
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    plan = solve(prepare(compose_cfg("+exp=perturb4pct")).terrain, Rewards(), GAMMA)
    assert out["oracle"]["min_energy"] == plan.min_energy.energy == 0.55
    assert out["gaps"]["discounted"] == pytest.approx(plan.discounted.value - out["greedy"]["episode_return"])
