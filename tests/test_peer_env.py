"""benchmarks/peers/independent_env.py, the peer's own MDP, held against the oracle and against
``HopperEnv``: two implementations of §2.2 written apart must agree on every transition of the
paper's maps, and the oracle's min-energy path must cost the same when flown in the peer's env.
Marked ``peers`` (Gymnasium comes with the ``peers`` extra); its modules are imported by the
fixture, so collecting the default suite imports none of them."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import ROOT, random_levels

from hopper_rl.env import HopperEnv
from hopper_rl.env.observations import observation_table
from hopper_rl.errors import HopperError
from hopper_rl.oracle import solve
from hopper_rl.terrain import Terrain, discrete

pytestmark = pytest.mark.peers

MAPS = ("discrete", "A", "B")


@pytest.fixture(scope="module")
def peer() -> SimpleNamespace:
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from gymnasium.utils.env_checker import check_env

    from benchmarks.peers import independent_env
    from benchmarks.peers.sb3_dqn import load_terrain

    return SimpleNamespace(env=independent_env, Env=independent_env.IndependentHopperEnv,
                           check_env=check_env, load_terrain=load_terrain)


def _actions_of(path: list[tuple[int, int]]) -> list[int]:
    """The actions that fly ``path`` (up, down, left, right = 0..3, as both envs number them)."""
    deltas = {(0, -1): 0, (0, 1): 1, (-1, 0): 2, (1, 0): 3}
    return [deltas[(x1 - x0, y1 - y0)] for (x0, y0), (x1, y1) in zip(path, path[1:], strict=False)]


@pytest.mark.parametrize("name", MAPS)
def test_oracle_path_costs_the_oracle_energy(peer, name):
    t = peer.load_terrain(name)
    best = solve(t).min_energy
    assert best is not None
    env = peer.Env(t)
    _, info = env.reset()
    assert info["cell"] == list(t.start)
    energy, moves = 0.0, {"walk": 0, "roll": 0, "hop": 0}
    actions = _actions_of(best.path)
    for i, a in enumerate(actions):
        _, reward, terminated, truncated, info = env.step(a)
        assert tuple(info["cell"]) == best.path[i + 1] and not truncated
        assert terminated == (i == len(actions) - 1)
        moves[info["move"]] += 1
        energy -= reward - (env.rewards.goal if info["reached_goal"] else 0.0)
    assert info["reached_goal"] and tuple(info["cell"]) == t.goal
    assert len(actions) == best.steps
    assert round(energy, 9) == round(best.energy, 9)
    assert moves == best.moves


def _cross_check(peer, t: Terrain) -> int:
    """Every cell x action of ``t``: the peer's step against HopperEnv's table. Returns the count."""
    table = HopperEnv(t).table
    ours_obs = observation_table(t, "vertices")
    env = peer.Env(t)
    n = 0
    for s in range(t.levels.size):
        for a in range(4):
            obs, info = env.reset(options={"cell": t.cell(s)})
            assert info["state"] == s and np.array_equal(obs, ours_obs[s])
            obs, reward, terminated, truncated, info = env.step(a)
            assert info["state"] == int(table.next_state[s, a]), (t.cell(s), a)
            assert reward == float(table.reward[s, a]), (t.cell(s), a)
            assert terminated == bool(table.terminal[s, a]), (t.cell(s), a)
            assert info["reached_goal"] == bool(table.reached_goal[s, a]), (t.cell(s), a)
            assert not truncated and np.array_equal(obs, ours_obs[info["state"]])
            n += 1
    return n


@pytest.mark.parametrize("name", MAPS)
def test_every_transition_equals_hopper_env(peer, name):
    t = peer.load_terrain(name)
    assert _cross_check(peer, t) == 4 * 900
    # The maps must exercise every kind of move, or the check proves less than it says.
    kinds = {peer.env.paper_step(t.levels, t.cell(s), a, t.goal).move for s in range(900) for a in range(4)}
    assert kinds == set(peer.env.MOVE_NAMES)


@pytest.mark.parametrize("seed", range(5))
def test_every_transition_equals_hopper_env_on_random_maps(peer, seed):
    # Level spreads of up to +-3 and non-square maps: many hazards, goal next to cliffs.
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(2, 7)), int(rng.integers(2, 7))
    t = Terrain(random_levels(rng, h, w), (0, 0), (w - 1, h - 1))
    assert _cross_check(peer, t) == 4 * h * w


@pytest.mark.parametrize("name", MAPS)
def test_observations_equal_ours(peer, name):
    t = peer.load_terrain(name)
    env = peer.Env(t)
    assert env.obs_table.dtype == np.float32
    assert np.array_equal(env.obs_table, observation_table(t, "vertices"))
    assert np.array_equal(env.obs_table, HopperEnv(t).observations.numpy())
    # Spec: the first cell's corners on a 30 x 30 map.
    step = 2.0 / 30
    assert np.allclose(env.obs_table[0], [-1, -1, -1 + step, -1, -1, -1 + step, -1 + step, -1 + step])


def test_rules_by_hand(peer):
    # Level map (rows y = 0, 1): from (1, 0): up off the map, down a roll, left a hop, right a
    # hazard (+2); the goal (2, 1) entered by a walk from (1, 1).
    levels = np.array([[2, 1, 3], [0, 0, 0]], dtype=np.int64)
    step, r = peer.env.paper_step, peer.env.PaperRewards()
    assert step(levels, (1, 0), 0, (2, 1)) == peer.env.Outcome((1, 0), 0.0, False, False, "blocked")
    assert step(levels, (1, 0), 1, (2, 1)) == peer.env.Outcome((1, 1), r.roll, False, False, "roll")
    assert step(levels, (1, 0), 2, (2, 1)) == peer.env.Outcome((0, 0), r.hop, False, False, "hop")
    assert step(levels, (1, 0), 3, (2, 1)) == peer.env.Outcome((2, 0), r.hazard, True, False, "hazard")
    assert step(levels, (1, 1), 3, (2, 1)) == peer.env.Outcome((2, 1), r.walk + r.goal, True, True, "walk")
    assert step(levels, (2, 1), 0, (0, 1)).move == "hazard"  # 0 -> 3: three levels up
    assert step(levels, (0, 0), 1, (0, 1)) == peer.env.Outcome((0, 1), -5.0, True, False, "hazard")  # 2 down


def test_step_cap_truncates_not_terminates(peer):
    env = peer.Env(discrete())
    env.reset(options={"cell": (0, 0)})
    for i in range(1000):  # up into the top edge: blocked, never ends by itself
        _, reward, terminated, truncated, info = env.step(0)
        assert reward == 0.0 and not terminated and info["move"] == "blocked"
        assert truncated == (i == 999)


def test_gymnasium_checker_and_bad_input(peer):
    peer.check_env(peer.Env(discrete(), max_steps=20), skip_render_check=True)
    env = peer.Env(discrete())
    with pytest.raises(HopperError, match="off the 30 x 30 map"):
        env.reset(options={"cell": (30, 0)})
    env.reset()
    with pytest.raises(HopperError, match="action must be in 0..3"):
        env.step(4)
    with pytest.raises(HopperError, match="max_steps"):
        peer.Env(discrete(), max_steps=0)
    t = discrete()
    scaled = Terrain(t.levels, t.start, t.goal, cost_scale=np.ones_like(t.levels, dtype=float))
    with pytest.raises(HopperError, match="scales move costs"):
        peer.Env(scaled)


def test_imports_nothing_from_hopper_rl_env():
    code = ("import sys; import benchmarks.peers.independent_env; "
            "bad = [m for m in sys.modules if m == 'hopper_rl.env' or m.startswith('hopper_rl.env.')]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, env={"PYTHONPATH": str(ROOT)})
