"""The rover's rules and the exact planner's outputs on hand-checked maps (issue 15): Table 1's
rewards and their refusals, every move kind from one cell, the plan's JSON, and the energy of given
paths, with values worked out in the comments."""

from __future__ import annotations

import numpy as np
import pytest

from hopper_rl.env.rules import (
    MoveKind,
    Rewards,
    check_off_map,
    classify,
    move,
    move_cost_scale,
    transition_table,
)
from hopper_rl.errors import HopperError
from hopper_rl.oracle import build_model, path_energy, solve
from hopper_rl.terrain import Terrain

# levels[y][x], W = 3, H = 2; goal (2, 1)
LEVELS = np.array([[0, 0, 1],
                   [-1, 3, 0]])


def test_rewards_defaults_and_refusals():
    r = Rewards()
    assert r.as_dict() == {"walk": 0.0, "roll": -0.05, "hop": -0.1, "goal": 10.0, "hazard": -5.0}
    assert [r.of(k) for k in MoveKind] == [0.0, -0.05, -0.1, -5.0, 0.0]  # blocked costs a walk
    w = Rewards(walk=-0.5)
    assert w.of(MoveKind.BLOCKED) == -0.5 and w.of(MoveKind.WALK) == -0.5
    for name in ("walk", "roll", "hop"):
        with pytest.raises(HopperError, match=rf"^env.reward.{name} must be <= 0 \(a move costs energy\), got 0.5$"):
            Rewards(**{name: 0.5})
    Rewards(walk=0.0, roll=0.0, hop=0.0, goal=-1.0, hazard=3.0)  # zero costs and any goal/hazard are fine


def test_off_map_modes_and_classification():
    assert check_off_map("blocked") == "blocked" and check_off_map("hazard") == "hazard"
    with pytest.raises(HopperError, match=r"^env.off_map must be one of \('blocked', 'hazard'\), got 'wrap'$"):
        check_off_map("wrap")
    with pytest.raises(HopperError, match="env.off_map"):
        transition_table(LEVELS, (2, 1), Rewards(), "wrap")
    assert [classify(d) for d in (-3, -2, -1, 0, 1, 2, 3)] == [
        MoveKind.HAZARD, MoveKind.HAZARD, MoveKind.ROLL, MoveKind.WALK, MoveKind.HOP, MoveKind.HAZARD, MoveKind.HAZARD]


@pytest.mark.parametrize("cell,action,off_map,expected", [
    # (cell, kind, reward, terminal, reached_goal)
    ((0, 0), 3, "blocked", ((1, 0), MoveKind.WALK, 0.0, False, False)),
    ((0, 0), 1, "blocked", ((0, 1), MoveKind.ROLL, -0.05, False, False)),
    ((1, 0), 3, "blocked", ((2, 0), MoveKind.HOP, -0.1, False, False)),
    ((1, 0), 1, "blocked", ((1, 1), MoveKind.HAZARD, -5.0, True, False)),  # the rover ends in the cell
    ((2, 0), 1, "blocked", ((2, 1), MoveKind.ROLL, 9.95, True, True)),  # roll into the goal: -0.05 + 10
    ((0, 0), 0, "blocked", ((0, 0), MoveKind.BLOCKED, 0.0, False, False)),
    ((0, 0), 2, "hazard", ((0, 0), MoveKind.HAZARD, -5.0, True, False)),  # off the map, stays put
    ((1, 1), 0, "blocked", ((1, 0), MoveKind.HAZARD, -5.0, True, False)),  # down three levels
])
def test_every_move_kind(cell, action, off_map, expected):
    step = move(LEVELS, cell, action, (2, 1), Rewards(), off_map)
    assert (step.cell, step.kind, step.terminal, step.reached_goal) == (expected[0], expected[1], *expected[3:])
    assert step.reward == pytest.approx(expected[2])
    t = transition_table(LEVELS, (2, 1), Rewards(), off_map)
    s = cell[1] * 3 + cell[0]
    n = expected[0][1] * 3 + expected[0][0]
    assert (int(t.next_state[s, action]), int(t.kind[s, action]), bool(t.terminal[s, action]),
            bool(t.reached_goal[s, action])) == (n, int(expected[1]), *expected[3:])
    assert t.reward[s, action] == pytest.approx(expected[2])


def test_cost_scale_is_the_mean_of_the_two_cells():
    scale = np.array([[1.0, 3.0, 2.0], [1.0, 1.0, 1.0]])
    assert move_cost_scale(scale, (0, 0), (1, 0)) == 2.0
    step = move(LEVELS, (1, 0), 3, (2, 1), Rewards(), "blocked", scale)  # hop, factor (3 + 2) / 2
    assert step.reward == pytest.approx(-0.25)
    blocked = move(LEVELS, (1, 0), 0, (2, 1), Rewards(walk=-0.01), "blocked", scale)  # stays: factor 3
    assert blocked.reward == pytest.approx(-0.03)
    hazard = move(LEVELS, (1, 0), 1, (2, 1), Rewards(), "blocked", scale)  # never scaled
    assert hazard.reward == -5.0
    goal = move(LEVELS, (2, 0), 1, (2, 1), Rewards(), "blocked", scale)  # roll * 1.5, goal unscaled
    assert goal.reward == pytest.approx(-0.075 + 10.0)


def test_plan_json_and_path_energies():
    t = Terrain(LEVELS, (0, 0), (2, 1))
    plan = solve(t, Rewards(), gamma=0.9)
    # the only way: walk right, hop onto (2, 0), roll into the goal
    assert plan.to_json()["min_energy"] == {"energy": 0.15, "steps": 3, "moves": {"walk": 1, "roll": 1, "hop": 1},
                                           "path": [[0, 0], [1, 0], [2, 0], [2, 1]]}
    js = plan.to_json()
    assert js["reachable"] is True
    # discounted: 0 + 0.9 * (-0.1) + 0.81 * 9.95
    assert js["discounted"]["value"] == pytest.approx(-0.09 + 0.81 * 9.95)
    assert js["discounted"]["reaches_goal"] is True and js["discounted"]["path"] == [[0, 0], [1, 0], [2, 0], [2, 1]]
    model = build_model(t)
    assert path_energy(model, [(0, 0), (0, 1), (0, 0), (1, 0)]) == 0.15  # roll, hop, walk
    assert path_energy(model, [(1, 0), (1, 1)]) is None  # a hazard is not a feasible step
    assert path_energy(model, [(0, 0), (2, 0)]) is None  # not a neighbour
    assert path_energy(model, [(0, 0)]) == 0.0


def test_unreachable_plan_json():
    walled = np.array([[0, 5, 0]])
    plan = solve(Terrain(walled, (0, 0), (2, 0)), Rewards(), gamma=0.9)
    js = plan.to_json()
    assert js["reachable"] is False and js["min_energy"] is None
    assert js["discounted"] == {"value": 0.0, "reaches_goal": False, "path": None}


def test_path_energy_scales_each_move_as_the_planner_does():
    from hopper_rl.oracle import min_energy_path

    # walk right (factor (1 + 3) / 2, cost 0), hop onto (2, 0) ((3 + 2) / 2 * 0.1 = 0.25), roll into
    # the goal ((2 + 1) / 2 * 0.05 = 0.075): 0.325, the planner's own total on the same (only) path
    scale = np.array([[1.0, 3.0, 2.0], [1.0, 1.0, 1.0]])
    model = build_model(Terrain(LEVELS, (0, 0), (2, 1), cost_scale=scale))
    path = [(0, 0), (1, 0), (2, 0), (2, 1)]
    assert path_energy(model, path) == 0.325
    best = min_energy_path(model)
    assert best.path == path and best.energy == 0.325


def test_path_energy_is_rounded_to_9_decimals_like_the_planner():
    from hopper_rl.oracle import min_energy_path

    # hop 0.1 + roll 0.0123456789 = 0.1123456789, rounded to 9 decimals by both
    model = build_model(Terrain(LEVELS, (0, 0), (2, 1)), Rewards(roll=-0.0123456789))
    assert path_energy(model, [(0, 0), (1, 0), (2, 0), (2, 1)]) == 0.112345679
    assert min_energy_path(model).energy == 0.112345679


def test_reachable_states_go_on_past_a_goal_found_first():
    from hopper_rl.oracle import reachable_states

    # flat 3 x 2 map, goal right of the start: the search meets the goal first (the last neighbour
    # pushed) and must still reach the other four cells through (0, 1)
    model = build_model(Terrain(np.zeros((2, 3), dtype=np.int64), (0, 0), (1, 0)))
    assert reachable_states(model) == {0, 1, 2, 3, 4, 5}
    # nothing beyond the goal: (2, 0) behind a wall at level 5 is reachable only through the goal
    walled = build_model(Terrain(np.array([[0, 0, 0], [0, 5, 5]]), (0, 0), (1, 0)))
    assert reachable_states(walled) == {0, 1, 3}


@pytest.mark.parametrize("off_map", ["blocked", "hazard"])
def test_oracle_model_equals_the_transition_table_with_its_dtypes(off_map):
    # the oracle builds its model cell by cell from move(); it must be the vectorised table exactly,
    # dtypes included (the stochastic oracle negates terminal and reached_goal with ~)
    t = Terrain(LEVELS, (0, 0), (2, 1))
    model, table = build_model(t, Rewards(), off_map), transition_table(LEVELS, (2, 1), Rewards(), off_map)
    for name in ("next_state", "reward", "terminal", "reached_goal", "kind"):
        got, want = getattr(model, name), getattr(table, name)
        assert got.dtype == want.dtype and got.shape == (6, 4) and np.array_equal(got, want), name
    assert table.terminal.dtype == bool and table.reached_goal.dtype == bool and table.kind.dtype == np.int64
    assert (model.terrain, model.rewards, model.off_map, model.cost_scale) == (t, Rewards(), off_map, None)


def test_value_iteration_refuses_what_did_not_converge():
    from hopper_rl.oracle import value_iteration

    # γ = 1, a walk costs 1e-9 and the goal lies behind a hazard (5 levels up): the values sink by
    # 1e-9 a sweep towards the hazard's -5, far more than the default 200 000 sweeps away
    model = build_model(Terrain(np.array([[0, 0, 5, 0]]), (0, 0), (3, 0)), Rewards(walk=-1e-9))
    with pytest.raises(HopperError, match=r"^value iteration did not converge in 200000 iterations \(γ=1.0\)$"):
        value_iteration(model, 1.0)
    with pytest.raises(HopperError, match=r"^value iteration did not converge in 7 iterations \(γ=1.0\)$"):
        value_iteration(model, 1.0, max_iterations=7)


def test_value_iteration_sweeps_at_most_max_iterations():
    from hopper_rl.oracle import value_iteration

    model = build_model(Terrain(LEVELS, (0, 0), (2, 1)))
    n = value_iteration(model, 0.9).iterations
    assert n > 2
    exact = value_iteration(model, 0.9, max_iterations=n)  # the sweep that converges is the last allowed
    assert (exact.iterations, exact.value) == (n, pytest.approx(-0.09 + 0.81 * 9.95))
    with pytest.raises(HopperError, match=rf"^value iteration did not converge in {n - 1} iterations \(γ=0.9\)$"):
        value_iteration(model, 0.9, max_iterations=n - 1)
