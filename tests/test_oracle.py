import itertools
import json

import numpy as np
import pytest
from conftest import random_levels, run_module

from hopper_rl.env.rules import NUM_ACTIONS, MoveKind, Rewards, move
from hopper_rl.oracle import build_model, min_energy_path, path_energy, solve, value_iteration
from hopper_rl.oracle.graph import feasible
from hopper_rl.terrain import Terrain, discrete, surface_a, surface_b

UP, DOWN, LEFT, RIGHT = range(4)


def test_fig3_only_left_and_up_are_feasible():
    # Fig. 3's situation: from the centre, up is one level up (hop), left one down (roll),
    # down and right differ by two levels (hazardous).
    levels = np.array([[0, 2, 0], [0, 1, 3], [0, -1, 0]])
    centre, goal = (1, 1), (0, 0)
    kinds = [move(levels, centre, a, goal).kind for a in range(4)]
    assert kinds == [MoveKind.HOP, MoveKind.HAZARD, MoveKind.ROLL, MoveKind.HAZARD]
    hazard = move(levels, centre, DOWN, goal)
    assert hazard.terminal and hazard.reward == -5.0 and hazard.cell == (1, 2)


def test_goal_reward_adds_to_move_and_off_map_modes():
    levels = np.array([[0, 1]])
    s = move(levels, (0, 0), RIGHT, (1, 0))
    assert s.terminal and s.reached_goal and s.reward == pytest.approx(10.0 - 0.1)
    blocked = move(levels, (0, 0), LEFT, (1, 0))
    assert blocked.kind == MoveKind.BLOCKED and not blocked.terminal and blocked.cell == (0, 0)
    hz = move(levels, (0, 0), LEFT, (1, 0), off_map="hazard")
    assert hz.terminal and hz.reward == -5.0 and hz.cell == (0, 0)


def test_hand_computed_detour():
    # A wall of level 2 between start and goal, with one gap: the cheapest way goes round it.
    levels = np.array([
        [0, 0, 0, 0, 0],
        [2, 2, 2, 0, 2],
        [0, 0, 0, 0, 0],
    ])
    t = Terrain(levels, (0, 2), (0, 0))
    me = min_energy_path(build_model(t))
    assert me.energy == 0.0 and me.steps == 8
    assert me.path == [(0, 2), (1, 2), (2, 2), (3, 2), (3, 1), (3, 0), (2, 0), (1, 0), (0, 0)]


def test_hop_versus_long_walk_tie_break():
    # Straight over a one-level bump costs 0.1+0.05; around it is free but longer.
    levels = np.array([[0, 1, 0], [0, 0, 0]])
    t = Terrain(levels, (0, 0), (2, 0))
    me = min_energy_path(build_model(t))
    assert (me.energy, me.steps) == (0.0, 4)
    costly = Rewards(walk=-0.1)  # now walking costs as much as hopping: 0.1+0.05 beats 0.4
    me2 = min_energy_path(build_model(t, costly))
    assert me2.energy == pytest.approx(0.15) and me2.steps == 2
    # equal energies: fewest steps wins
    eq = Rewards(walk=-0.05, roll=-0.05, hop=-0.05)
    me3 = min_energy_path(build_model(t, eq))
    assert me3.steps == 2 and me3.energy == pytest.approx(0.1)


def test_unreachable():
    levels = np.array([[0, 5, 0]])
    p = solve(Terrain(levels, (0, 0), (2, 0)))
    assert not p.reachable and p.min_energy is None


def _brute_force(model):
    t = model.terrain
    start, goal = t.index(t.start), t.index(t.goal)
    best = None

    def dfs(s, visited, energy, steps):
        nonlocal best
        if s == goal:
            key = (round(energy, 9), steps)
            best = key if best is None or key < best else best
            return
        for a in range(NUM_ACTIONS):
            if feasible(model, s, a):
                n = int(model.next_state[s, a])
                if n not in visited:
                    dfs(n, visited | {n}, energy - model.rewards.of(MoveKind(model.kind[s, a])),
                        steps + 1)

    dfs(start, {start}, 0.0, 0)
    return best


@pytest.mark.parametrize("seed", range(60))
def test_dijkstra_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(2, 4)), int(rng.integers(2, 5))
    levels = random_levels(rng, h, w, spread=2)
    cells = [(x, y) for y in range(h) for x in range(w)]
    i, j = rng.choice(len(cells), 2, replace=False)
    t = Terrain(levels, cells[i], cells[j])
    rewards = Rewards(walk=-float(rng.choice([0, 0.01])), roll=-0.05, hop=-0.1)
    model = build_model(t, rewards)
    me = min_energy_path(model)
    bf = _brute_force(model)
    if bf is None:
        assert me is None
    else:
        assert (round(me.energy, 9), me.steps) == bf
        assert path_energy(model, me.path) == pytest.approx(me.energy)
        assert me.path[0] == t.start and me.path[-1] == t.goal


@pytest.mark.parametrize("seed", range(12))
def test_value_iteration_matches_best_policy(seed):
    rng = np.random.default_rng(100 + seed)
    levels = random_levels(rng, 2, 3, spread=1)
    t = Terrain(levels, (0, 0), (2, 1))
    gamma = float(rng.choice([0.5, 0.9, 0.99]))
    model = build_model(t)
    sol = value_iteration(model, gamma)
    n = model.next_state.shape[0]
    goal = t.index(t.goal)
    best = -np.inf
    for policy in itertools.product(range(4), repeat=n):
        a = np.array(policy)
        p = np.zeros((n, n))
        r = model.reward[np.arange(n), a]
        for s in range(n):
            if s != goal and not model.terminal[s, a[s]]:
                p[s, model.next_state[s, a[s]]] = 1.0
        r[goal] = 0.0
        v = np.linalg.solve(np.eye(n) - gamma * p, r)
        best = max(best, v[t.index(t.start)])
    assert sol.value == pytest.approx(best, abs=1e-9)


def test_discounted_optimum_may_never_go():
    # A long, costly route: hop-hop-hop early, goal far away; with gamma 0.9 staying is better.
    levels = np.array([[0, 1, 2, 3] + [3] * 40])
    t = Terrain(levels, (0, 0), (43, 0))
    sol = value_iteration(build_model(t), 0.9)
    assert not sol.reaches_goal and sol.path is None and sol.value == pytest.approx(0.0)
    sol1 = value_iteration(build_model(t), 1.0)
    assert sol1.reaches_goal and sol1.value == pytest.approx(10.0 - 0.3)
    assert len(sol1.path) == 44


def test_paper_maps():
    p = solve(discrete())
    assert p.reachable and p.min_energy.steps == 48  # the paper's §4.1 optimum has 48 steps
    assert p.min_energy.moves["roll"] > 0 and p.min_energy.moves["hop"] > 0
    for gen in (surface_a, surface_b):
        p = solve(gen())
        assert p.reachable and p.min_energy.energy > 0
        assert p.discounted.reaches_goal


def test_plan_cli_json(tmp_path):
    f = tmp_path / "m.csv"
    f.write_text("0,0,1\n0,5,1\n")
    r = run_module("hopper_rl.plan", "terrain=file", f"terrain.path={f}", "terrain.start=[0,0]",
                   "terrain.goal=[2,1]", "env.reward.hop=-0.2", "agent.gamma=0.5")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["reachable"] is True
    assert out["min_energy"] == {"energy": 0.2, "steps": 3, "moves": {"walk": 2, "roll": 0, "hop": 1},
                                 "path": [[0, 0], [1, 0], [2, 0], [2, 1]]}
    assert out["discounted"]["path"] == [[0, 0], [1, 0], [2, 0], [2, 1]]
    # walk (0), hop (-0.2, discounted once), walk into the goal (+10, discounted twice)
    assert out["discounted"]["value"] == pytest.approx(0.5 * -0.2 + 0.25 * 10)


@pytest.mark.parametrize(
    "content,args,message",
    [
        ("0,0\n0\n", ["terrain.start=[0,0]", "terrain.goal=[1,0]"], "ragged"),
        ("0,a\n0,0\n", ["terrain.start=[0,0]", "terrain.goal=[1,0]"], "not an integer"),
        ("", ["terrain.start=[0,0]", "terrain.goal=[1,0]"], "empty"),
        ("0,0\n0,0\n", ["terrain.start=[0,0]", "terrain.goal=[0,0]"], "same cell"),
        ("0,0\n0,0\n", ["terrain.start=[0,0]", "terrain.goal=[3,0]"], "off the"),
        ("0,9\n9,0\n", ["terrain.start=[0,0]", "terrain.goal=[1,1]"], "unreachable"),
    ],
)
def test_plan_cli_bad_input(tmp_path, content, args, message):
    f = tmp_path / "m.csv"
    f.write_text(content)
    r = run_module("hopper_rl.plan", "terrain=file", f"terrain.path={f}", *args)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]


def test_plan_cli_missing_file(tmp_path):
    r = run_module("hopper_rl.plan", "terrain=file", f"terrain.path={tmp_path / 'x.csv'}",
                   "terrain.start=[0,0]", "terrain.goal=[1,0]")
    assert r.returncode == 2 and "not found" in r.stderr and "Traceback" not in r.stderr
