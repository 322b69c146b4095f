"""experiments/repaired/objectives.py's decision gaps, against a corridor worked by hand."""

from __future__ import annotations

import pathlib
import sys

import pytest
from helpers import TINY, compose_cfg

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments" / "repaired"))

from objectives import excess_energy, generated_cell, route_gaps, scored  # noqa: E402

X10 = (10, 0, 10, -5)


def test_the_gap_is_staying_put_against_the_next_step_of_the_route():
    # detour6: start (0, 5), goal (0, 0), a wall between them: the route is 13 free walks round it.
    # V*(d) = 10 γ^(d-1) at d walks from the goal; at the start, on the map's edge, the best wrong move
    # is the blocked one (it stays: Q = γ V*), so the gap is 10 γ^12 (1 - γ), the route's smallest
    task = scored(compose_cfg(*TINY))
    for gamma in (0.98, 0.995):
        g = route_gaps(task, gamma, X10)
        expected = 10 * gamma**12 * (1 - gamma)
        # every walk is free, so both readings meet the blocked move there
        assert g == pytest.approx({"any_min": expected, "any_start": expected, "bar_min": expected,
                                   "bar_start": expected}, abs=1e-9)
    # γ = 1 with a step cost: staying costs one step more, wherever it is
    g = route_gaps(task, 1.0, (10, 0.01, 10, -5))
    assert (g["any_min"], g["any_start"]) == pytest.approx((0.01, 0.01), abs=1e-9)


def test_an_equal_energy_choice_is_not_a_decision_the_bar_needs():
    # terrainB's start under γ 0.98, moves x10: walking to (4, 28) and rolling from there is best; rolling
    # first costs the same energy, the roll's 0.5 discounted once less: any-gap 0.5 (1 - γ). Stepping
    # back up the map (the policy then returns: a loop) is the nearest choice that fails the bar.
    g = route_gaps(scored(compose_cfg("+exp=terrainB")), 0.98, X10)
    assert g["any_start"] == pytest.approx(0.5 * (1 - 0.98), abs=1e-9)
    assert g["bar_start"] > 3 * g["any_start"]


def test_an_objective_whose_goal_is_worth_less_than_the_route_never_sets_out():
    # discrete: the min-energy route costs 0.25 (two rolls, a hop, ...); x10 that is 2.5, against a
    # goal of 0.1 discounted: the optimum stays put (None, `—` / `*` in the tables); with a goal of
    # 10 and γ 0.99 it is the min-energy route (objectives.md's row, 0 on discrete)
    task = scored(compose_cfg("+exp=discrete"))
    assert excess_energy(task, 0.9, (10, 0, 0.1, -5)) is None
    assert excess_energy(task, 0.99, (10, 0, 10, -5)) == 0


def test_the_generated_cell_counts_exact_maps_and_marks_the_ones_that_never_set_out():
    assert generated_cell([0, 0, 0]) == "3"
    assert generated_cell([0, None, 0.25, 0]) == "2 (not: 1*, 2)"
    assert generated_cell([0.5] * 9 + [0]) == "1 (not: 0, 1, 2, 3, 4, 5, 6, 7 ...)"
