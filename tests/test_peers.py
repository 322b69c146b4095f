"""The peer baseline (benchmarks/peers): the Gymnasium wrapper is our MDP, and the SB3 DQN runner
returns well-formed, reproducible results. Marked ``peers``: ``make test-peers`` installs the
``peers`` extra (Stable-Baselines3, Gymnasium) and runs them; the default suite deselects them. The
extra's modules are imported by the ``peers`` fixture, not at the top, so that collecting the
default suite imports none of them; without the extra these tests error instead of skipping. Runs
are bounded by frames, never by a wall-clock cap (``wall_cap_s=inf``), so no result depends on the
machine's load."""

from __future__ import annotations

import math
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import ROOT, random_levels

from hopper_rl.env import Rewards, transition_table
from hopper_rl.env.observations import observation_table
from hopper_rl.errors import HopperError
from hopper_rl.oracle import solve
from hopper_rl.terrain import Terrain, discrete

pytestmark = pytest.mark.peers


@pytest.fixture(scope="module")
def peers() -> SimpleNamespace:
    """Gymnasium's env checker and benchmarks/peers' wrapper and SB3 runner (the peers extra)."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from gymnasium.utils.env_checker import check_env

    from benchmarks.peers import sb3_dqn
    from benchmarks.peers.gym_env import HopperGymEnv

    return SimpleNamespace(check_env=check_env, HopperGymEnv=HopperGymEnv, greedy_rollout=sb3_dqn.greedy_rollout,
                           is_optimal=sb3_dqn.is_optimal, load_terrain=sb3_dqn.load_terrain,
                           make_dqn=sb3_dqn.make_dqn, run_sb3_dqn=sb3_dqn.run_sb3_dqn,
                           make_env=sb3_dqn.make_env, main=sb3_dqn.main)


# A 4 x 4 map with 2-level walls (hazards) across the direct routes: the optimum goes through
# the gap at x = 2 and costs one hop and one roll (6 steps, energy 0.15).
TINY = np.array(
    [
        [0, 0, 0, 0],
        [2, 2, 0, 1],
        [0, 0, 0, 1],
        [0, 2, 2, 0],
    ],
    dtype=np.int64,
)


def tiny() -> Terrain:
    return Terrain(TINY, (0, 0), (3, 3), name="tiny")


@pytest.mark.parametrize("obs", ["vertices", "onehot", "patch"])
@pytest.mark.parametrize("start_mode", ["fixed", "random"])
def test_check_env(peers, obs, start_mode):
    peers.check_env(peers.HopperGymEnv(discrete(), observation=obs, start_mode=start_mode, max_steps=20),
                    skip_render_check=True)


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("off_map", ["blocked", "hazard"])
def test_transitions_equal_the_table(peers, seed, off_map):
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(2, 6)), int(rng.integers(2, 6))
    t = Terrain(random_levels(rng, h, w), (0, 0), (w - 1, h - 1))
    rewards = Rewards(walk=-0.01, roll=-0.05, hop=-0.1, goal=10.0, hazard=-5.0)
    tab = transition_table(t.levels, t.goal, rewards, off_map)
    obs_table = observation_table(t, "vertices")
    env = peers.HopperGymEnv(t, rewards, off_map, max_steps=100)
    for s in range(h * w):
        for a in range(4):
            obs, info = env.reset(options={"state": s})
            assert np.array_equal(obs, obs_table[s]) and info["state"] == s
            obs, reward, terminated, truncated, info = env.step(a)
            n = int(tab.next_state[s, a])
            assert info["state"] == n and info["cell"] == list(t.cell(n))
            assert np.array_equal(obs, obs_table[n])
            assert reward == pytest.approx(float(tab.reward[s, a]))
            assert terminated == bool(tab.terminal[s, a]) and not truncated
            assert info["reached_goal"] == bool(tab.reached_goal[s, a])


def test_truncation_is_distinct_from_termination(peers):
    t = Terrain(np.array([[0, 0, 0], [0, 0, 0], [0, 0, 5]]), (0, 0), (1, 0))
    env = peers.HopperGymEnv(t, max_steps=3)
    env.reset()
    for i in range(3):  # bump into the top wall: never terminates
        _, _, terminated, truncated, _ = env.step(0)
        assert not terminated and truncated == (i == 2)
    # A hazard on the capped step is a termination, not a truncation.
    env.reset(options={"cell": (2, 1)})
    env.step(0)
    env.step(1)
    _, reward, terminated, truncated, _ = env.step(1)
    assert terminated and not truncated and reward == Rewards().hazard


def test_seeded_reset_and_bad_input(peers):
    env = peers.HopperGymEnv(discrete(), start_mode="random")
    firsts = [env.reset(seed=7)[1]["state"] for _ in range(2)]
    assert firsts[0] == firsts[1] != env.terrain.index(env.terrain.goal)
    assert peers.HopperGymEnv(discrete()).reset(seed=3)[1]["cell"] == [2, 27]  # fixed: the paper's start
    with pytest.raises(HopperError):
        env.reset(options={"cell": (30, 0)})
    with pytest.raises(HopperError):
        env.step(4)


def test_greedy_rollout_outcomes_and_optimality(peers):
    env = peers.HopperGymEnv(tiny())
    plan = solve(env.terrain)
    assert plan.min_energy is not None
    # The oracle's own path, as a per-cell action table, is optimal.
    actions = np.zeros(16, dtype=np.int64)
    deltas = {(0, -1): 0, (0, 1): 1, (-1, 0): 2, (1, 0): 3}
    for (x0, y0), (x1, y1) in zip(plan.min_energy.path, plan.min_energy.path[1:], strict=False):
        actions[env.terrain.index((x0, y0))] = deltas[(x1 - x0, y1 - y0)]
    g = peers.greedy_rollout(actions, env)
    assert g.outcome == "goal" and g.path == plan.min_energy.path
    assert g.energy == plan.min_energy.energy and g.steps == plan.min_energy.steps
    assert peers.is_optimal(g, plan.min_energy.energy, plan.min_energy.steps)
    assert peers.greedy_rollout(np.zeros(16, dtype=np.int64), env).outcome == "loop"  # up into the wall
    assert peers.greedy_rollout(np.ones(16, dtype=np.int64), env).outcome == "hazard"  # down onto level 2


def _without_timing(r: dict) -> dict:
    """A result minus its wall-clock numbers, which no seed can make reproducible."""
    timed = ("first_goal_eval", "first_optimal_eval", "first_train_goal")
    out = {k: v for k, v in r.items() if k not in ("seconds", "fps", *timed)}
    for key in timed:
        out[key] = None if r[key] is None else r[key]["frames"]
    return out


def test_short_sb3_run_is_well_formed_and_reproducible(peers):
    runs = [peers.run_sb3_dqn(tiny(), seed=1, wall_cap_s=math.inf, max_frames=500, eval_every=100) for _ in range(2)]
    r = runs[0]
    for key in ("reached_optimal", "seconds", "frames", "final_energy", "final_steps", "oracle_energy",
                "oracle_steps"):
        assert key in r
    assert isinstance(r["reached_optimal"], bool) and r["seconds"] > 0
    assert 0 < r["frames"] <= 500
    assert r["oracle_energy"] == pytest.approx(solve(tiny()).min_energy.energy)
    assert r["final_outcome"] in ("goal", "hazard", "loop", "cap")
    assert (r["final_energy"] is None) == (r["final_outcome"] != "goal")
    assert r["stop"] == ("optimal" if r["reached_optimal"] else "max_frames")
    assert _without_timing(runs[0]) == _without_timing(runs[1])


def test_paper_settings_reach_sb3(peers):
    model = peers.make_dqn(peers.HopperGymEnv(tiny()), seed=0, total_frames=36_000)
    assert (model.batch_size, model.buffer_size, model.gamma) == (32, 20_000, 0.9)
    assert model.target_update_interval == 300 and model.learning_starts == 200
    assert model.exploration_fraction == pytest.approx(0.1)  # 3600 of 36000 frames
    assert type(model.policy.optimizer).__name__ == "RMSprop"
    assert model.policy.optimizer.param_groups[0]["lr"] == 0.0025
    linears = [m for m in model.q_net.q_net if hasattr(m, "out_features")]
    assert [m.out_features for m in linears] == [15, 15, 4]


def test_load_terrain_matches_the_generators(peers):
    assert np.array_equal(peers.load_terrain("discrete").levels, discrete().levels)
    assert peers.load_terrain("B", perturb=4).perturbed  # §4.2.2: 36 cells
    assert len(peers.load_terrain("B", perturb=4).perturbed) == 36


def test_sb3_reaches_the_optimum_on_the_tiny_map(peers):
    # ~1000 frames (2 s) with torch 2.14.1 / SB3 2.9.2; the frame budget leaves a wide margin.
    r = peers.run_sb3_dqn(tiny(), seed=0, wall_cap_s=math.inf, max_frames=30_000, eval_every=250)
    assert r["reached_optimal"], r


@pytest.mark.parametrize("name", ["discrete", "B"])
def test_greedy_scoring_is_the_same_in_both_envs(peers, name):
    # The runner scores a greedy policy by stepping the env it trained on; for the same action
    # table the independent env and ours must give the same outcome, steps, energy and path.
    t = peers.load_terrain(name)
    ours, theirs = peers.make_env("tables", t), peers.make_env("independent", t)
    rng = np.random.default_rng(0)
    outcomes = set()
    for _ in range(200):
        actions = rng.integers(0, 4, size=t.levels.size)
        g = peers.greedy_rollout(actions, theirs)
        assert g == peers.greedy_rollout(actions, ours)
        outcomes.add(g.outcome)
    assert "loop" in outcomes and "goal" not in outcomes  # random tables: no goal 50 cells away
    plan = solve(t).min_energy
    deltas = {(0, -1): 0, (0, 1): 1, (-1, 0): 2, (1, 0): 3}
    actions = np.zeros(t.levels.size, dtype=np.int64)
    for (x0, y0), (x1, y1) in zip(plan.path, plan.path[1:], strict=False):
        actions[t.index((x0, y0))] = deltas[(x1 - x0, y1 - y0)]
    for env in (ours, theirs):
        g = peers.greedy_rollout(actions, env)
        assert (g.outcome, g.steps, g.energy, g.path) == ("goal", plan.steps, plan.energy, plan.path)


def test_budget_run_trains_every_frame_and_reports_behaviour(peers):
    runs = [peers.run_sb3_dqn(tiny(), seed=0, wall_cap_s=math.inf, max_frames=3000, eval_every=500,
                              until="budget") for _ in range(2)]
    r = runs[0]
    assert r["env"] == "independent" and r["stop"] == "max_frames" and r["frames"] == 3000
    assert r["evaluations"] == 6 and [row[0] for row in r["greedy_trace"]] == [500, 1000, 1500, 2000, 2500, 3000]
    assert r["goal_evaluations"] == sum(row[1] == "goal" for row in r["greedy_trace"])
    assert r["behaviour_episodes"] == min(100, r["episodes"]) and r["episodes"] > 0
    assert 0.0 <= r["behaviour_success"] <= 1.0
    # Early epsilon ~ 1 on a map walled by hazards: some episodes end at the goal, some do not.
    assert 0 < r["train_goals"] < r["episodes"]
    assert r["final_optimal"] == (r["final_outcome"] == "goal" and r["energy_gap"] == 0.0
                                  and r["final_steps"] <= 1.05 * r["oracle_steps"])
    # The tiny map is learnt in ~1000 frames (test_sb3_reaches_the_optimum_on_the_tiny_map).
    assert r["reached_optimal"] and r["first_optimal_eval"]["frames"] <= 3000
    assert _without_timing(runs[0]) == _without_timing(runs[1])


def test_independent_env_refuses_other_readings_and_the_cli_fails_in_one_line(peers, capsys):
    with pytest.raises(HopperError, match="use env='tables'"):
        peers.make_env("independent", tiny(), rewards=Rewards(roll=-0.02))
    with pytest.raises(HopperError, match="use env='tables'"):
        peers.make_env("independent", tiny(), observation="onehot")
    with pytest.raises(HopperError, match="env must be one of"):
        peers.make_env("gym", tiny())
    with pytest.raises(HopperError, match="until must be one of"):
        peers.run_sb3_dqn(tiny(), seed=0, wall_cap_s=math.inf, max_frames=10, until="forever")
    assert peers.main(["--cap", "0"]) == 2
    err = capsys.readouterr().err
    assert err == "error: --cap must be > 0, got 0.0\n"
