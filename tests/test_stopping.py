"""The fixed-point stopping rule (hopper_rl/train/stopping.py) on hand-made maps, with the optimal
Q table computed independently here (Bellman-Ford over the environment's transition table)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hopper_rl.env.rules import Rewards, transition_table
from hopper_rl.errors import HopperError
from hopper_rl.train.stopping import TransitionModel, optimistic_q

# agent=tabular's learning reward: 20 x move reward - 0.02 per step, goal 0, hazard -1000
LEARNING = Rewards(walk=-0.02, roll=20 * -0.05 - 0.02, hop=20 * -0.1 - 0.02, goal=0.0, hazard=-1000.0)

# 2 rows x 3 columns (non-square, so an x/y swap shows): a cliff (+2) in the middle of the top row.
LEVELS = np.array([[0, 2, 0],
                   [0, 1, 0]])
START, GOAL = (0, 0), (2, 0)  # [x, y]
W = LEVELS.shape[1]


def index(cell: tuple[int, int]) -> int:
    return cell[1] * W + cell[0]


def table():
    return transition_table(LEVELS, GOAL, LEARNING, "blocked")


def optimal_q(t, gamma: float = 1.0) -> np.ndarray:
    """Q* by repeated Bellman backups from the pessimistic start until nothing moves."""
    q = np.full(t.reward.shape, -1000.0)
    for _ in range(1000):
        v = q.max(-1)
        new = t.reward + gamma * (~t.terminal) * v[t.next_state]
        if np.allclose(new, q, atol=0, rtol=0):
            return q
        q = new
    raise AssertionError("no fixed point")


def full_model(t) -> TransitionModel:
    s, a = np.meshgrid(np.arange(t.reward.shape[0]), np.arange(4), indexing="ij")
    model = TransitionModel(t.reward.shape[0])
    model.observe(torch.as_tensor(s.ravel()), torch.as_tensor(a.ravel()), torch.as_tensor(t.next_state.ravel()),
                  torch.as_tensor(t.reward.ravel()), torch.as_tensor(t.terminal.ravel()))
    return model


def test_optimal_q_is_the_fixed_point_and_everything_is_covered():
    t = table()
    q = optimal_q(t)
    # by hand: from the start, right is a +2 cliff (hazard); the route goes round it through row 1:
    # (0,0) -down-> (0,1) walk, -right-> (1,1) hop, -right-> (2,1) roll, -up-> (2,0) walk + goal (0)
    assert q[index(START)].max() == pytest.approx(-0.02 - 2.02 - 1.02 - 0.02)
    check = full_model(t).check(torch.as_tensor(q), 1.0, index(START))
    assert check.covered and check.untried == 0
    assert check.residual == pytest.approx(0.0, abs=1e-12)
    assert check.holds(1e-9)


def test_a_value_still_on_its_way_is_not_a_fixed_point():
    t = table()
    q = optimal_q(t)
    q[index((0, 1)), 3] -= 0.5  # the start's route is seen as worse than it is: not settled
    check = full_model(t).check(torch.as_tensor(q), 1.0, index(START))
    assert check.residual == pytest.approx(0.5)
    assert not check.covered  # the greedy path now turns back up to the start: a loop
    assert not check.holds(1e-3)


def test_an_untried_action_on_a_reachable_cell_blocks_the_stop():
    t = table()
    model = TransitionModel(6)
    for s in range(6):
        for a in range(4):
            if (s, a) == (index((2, 1)), 1):  # (2,1) -down-> never tried; (2,1) is on the route
                continue
            model.observe(torch.tensor([s]), torch.tensor([a]), torch.tensor([int(t.next_state[s, a])]),
                          torch.tensor([float(t.reward[s, a])], dtype=torch.float64),
                          torch.tensor([bool(t.terminal[s, a])]))
    check = model.check(torch.as_tensor(optimal_q(t)), 1.0, index(START))
    assert check.untried == 1 and not check.covered and not check.holds(1.0)
    assert check.reachable_cells == 5  # every cell but the goal, which only terminal moves enter


def test_cells_behind_terminal_moves_need_not_be_tried():
    t = table()
    model = TransitionModel(6)
    # only the start's four actions: down (0,1) and the blocked moves are non-terminal -> (0,1) is reachable
    s = index(START)
    for a in range(4):
        model.observe(torch.tensor([s]), torch.tensor([a]), torch.tensor([int(t.next_state[s, a])]),
                      torch.tensor([float(t.reward[s, a])], dtype=torch.float64),
                          torch.tensor([bool(t.terminal[s, a])]))
    reach = model.reachable(torch.tensor([s]))
    assert reach.nonzero().flatten().tolist() == sorted({s, index((0, 1))})
    assert model.check(torch.as_tensor(optimal_q(t)), 1.0, s).untried == 4


def test_contradicting_observations_are_refused():
    model = TransitionModel(6)
    one = [torch.tensor([0]), torch.tensor([1])]
    model.observe(*one, torch.tensor([3]), torch.tensor([-0.02]), torch.tensor([False]))
    model.observe(*one, torch.tensor([3]), torch.tensor([-0.02]), torch.tensor([False]))
    assert model.contradictions == 0
    model.observe(*one, torch.tensor([4]), torch.tensor([-0.02]), torch.tensor([False]))  # a slip
    with pytest.raises(HopperError, match="deterministic"):
        model.check(torch.zeros(6, 4), 1.0, 0)


def test_state_dict_round_trip():
    model = full_model(table())
    copy = TransitionModel(6)
    copy.load_state_dict(model.state_dict())
    q = torch.as_tensor(optimal_q(table()))
    assert copy.check(q, 1.0, 0) == model.check(q, 1.0, 0)


def test_optimistic_bound_by_hand():
    # 2 x 3 grid, goal (2, 0); per-move reward at most -0.02, goal reward 0
    upper = optimistic_q(2, 3, GOAL, -0.02, 0.0)
    # from (0,1): up -> (0,0), 1 move + |0-2|+|0-0| = 3 moves; right -> (1,1): 1 + 1 + 1 = 3; left is off the map
    # (stays on (0,1)): 1 + 2 + 1 = 4; from (1,0): right enters the goal: 1 move
    assert upper[index((0, 1))].tolist() == pytest.approx([-0.06, -0.08, -0.08, -0.06])
    assert upper[index((1, 0)), 3] == pytest.approx(-0.02)
    with pytest.raises(HopperError, match="negative"):
        optimistic_q(2, 3, GOAL, 0.0, 0.0)


def one_by_one(model: TransitionModel, t, pairs) -> None:
    for s, a in pairs:
        model.observe(torch.tensor([s]), torch.tensor([a]), torch.tensor([int(t.next_state[s, a])]),
                      torch.tensor([float(t.reward[s, a])], dtype=torch.float64),
                          torch.tensor([bool(t.terminal[s, a])]))


def test_untried_moves_that_cannot_beat_the_start_do_not_block_the_stop():
    t = table()
    q = optimal_q(t)  # start's value -3.08 (the detour round the cliff)
    upper = optimistic_q(2, 3, GOAL, -0.02, 0.0)
    everything = [(s, a) for s in range(6) for a in range(4)]
    # (2,1) -down-> is off the map (stays): its best case is -0.02 - 0.02 = -0.04 after reaching (2,1),
    # where the best known return from the start is -3.06: -3.10 < -3.08, it cannot beat the start.
    model = TransitionModel(6)
    one_by_one(model, t, [p for p in everything if p != (index((2, 1)), 1)])
    check = model.check(torch.as_tensor(q), 1.0, index(START), upper)
    assert check.untried == 1 and check.open == 0 and check.covered and check.holds(1e-9)
    # (0,0) -right-> (the cliff) untried: its best case (-0.02 * 2 = -0.04 from the start) beats -3.08
    model = TransitionModel(6)
    one_by_one(model, t, [p for p in everything if p != (index(START), 3)])
    check = model.check(torch.as_tensor(q), 1.0, index(START), upper)
    assert check.untried == 1 and check.open == 1 and not check.holds(1.0)


def test_wrong_values_where_no_better_path_can_pass_do_not_block_the_stop():
    t = table()
    q = optimal_q(t)
    q[index((1, 0)), 0] = -999.0  # the cliff top's blocked move: reached at -4.06, at best -0.04 more
    upper = optimistic_q(2, 3, GOAL, -0.02, 0.0)
    assert full_model(t).check(torch.as_tensor(q), 1.0, index(START), upper).holds(1e-9)
    assert full_model(t).check(torch.as_tensor(q), 1.0, index(START)).residual \
        == pytest.approx(999 - 2.08)  # against -0.02 + V(1,0) = -0.02 - 2.06
    q[index((0, 1)), 3] -= 0.5  # on the route: always checked
    assert not full_model(t).check(torch.as_tensor(q), 1.0, index(START), upper).holds(1e-3)


def test_best_returns_over_tried_moves():
    t = table()
    model = full_model(t)
    g = model.best_returns(index(START))
    assert g[index((0, 1))] == pytest.approx(-0.02)
    assert g[index((1, 1))] == pytest.approx(-2.04)
    assert g[index((2, 1))] == pytest.approx(-3.06)
    assert g[index((1, 0))] == pytest.approx(-4.06)  # the cliff top, by a hop from (1,1)
    assert g[index(GOAL)] == -float("inf")  # only terminal moves enter the goal


def test_value_sweeps_reach_the_optimal_q_on_tried_moves_and_leave_untried_ones():
    t = table()
    model = full_model(t)
    model.tried[index((2, 1)), 1] = False  # one move never tried: its value must stay where it was
    q = torch.full((6, 4), -1000.0, dtype=torch.float64)
    sweeps = model.sweep(q, 1.0, 1000)
    # the optimum of the known MDP: Q* of the map with that move removed (computed here, independently)
    known = t.reward.copy(), t.next_state.copy(), t.terminal.copy()
    expected = np.full(t.reward.shape, -1000.0)
    for _ in range(100):
        v = expected.max(-1)
        new = np.where(model.tried.numpy(), known[0] + (~known[2]) * v[known[1]], expected)
        if np.array_equal(new, expected):
            break
        expected = new
    assert torch.equal(q, torch.as_tensor(expected)) and q[index((2, 1)), 1] == -1000.0
    assert q[index(START)].max() == pytest.approx(-0.02 - 2.02 - 1.02 - 0.02)  # the route by hand, above
    assert 0 < sweeps < 1000 and model.sweep(q, 1.0, 1000) == 0  # converged: another sweep changes nothing
    # at most max_sweeps backups: one sweep from the pessimistic start only reaches the goal's neighbours
    one = torch.full((6, 4), -1000.0, dtype=torch.float64)
    assert model.sweep(one, 1.0, 1) == 1 and one[index(START)].max() < -100
    assert model.check(q, 1.0, index(START)).residual == pytest.approx(0.0, abs=1e-12)
