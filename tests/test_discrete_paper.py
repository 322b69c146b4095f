"""The discrete map with the paper's character (conf/terrain/discrete_paper.yaml): its statistics,
computed from the map and the oracle, against Fig. 9-10's description; today's `discrete` kept."""

import numpy as np
import pytest
from helpers import compose_cfg

from hopper_rl.env.rules import MoveKind
from hopper_rl.errors import HopperError
from hopper_rl.oracle import build_model, solve
from hopper_rl.terrain import discrete, discrete_paper, make_terrain


def _stats(terrain):
    model = build_model(terrain)
    plan = solve(terrain)
    me = plan.min_energy
    h, w = terrain.levels.shape
    hazard_move = model.kind == int(MoveKind.HAZARD)
    steps = [(b[0] - a[0], b[1] - a[1]) for a, b in zip(me.path, me.path[1:], strict=False)]
    return {
        "below": int((terrain.levels < 0).sum()),
        "hazard_cells": int(hazard_move.any(axis=1).sum()),  # cells with a hazardous neighbour
        "steps": me.steps, "energy": me.energy, "moves": me.moves,
        "route_on_edge": sum(x in (0, w - 1) or y in (0, h - 1) for x, y in me.path),
        "route_in_rim": sum(min(x, y, w - 1 - x, h - 1 - y) < 3 for x, y in me.path),  # within 3 cells of the edge
        "turns": sum(d != e for d, e in zip(steps, steps[1:], strict=False)),
        "route_beside_hazard": sum(bool(hazard_move[terrain.index(c)].any()) for c in me.path),
        "discounted_reaches": plan.discounted.reaches_goal,
        "discounted_steps": None if plan.discounted.path is None else len(plan.discounted.path) - 1,
    }


def test_config_builds_the_generator_defaults():
    t = make_terrain(compose_cfg("terrain=discrete_paper").terrain)
    assert np.array_equal(t.levels, discrete_paper().levels)
    assert (t.start, t.goal, t.name) == ((2, 27), (26, 3), "discrete_paper")
    exp = make_terrain(compose_cfg("+exp=discrete_paper").terrain)
    assert np.array_equal(exp.levels, t.levels)


def test_statistics_have_the_papers_character():
    s = _stats(discrete_paper())
    assert s["below"] == 379  # 42 % of the cells below sea level
    assert s["hazard_cells"] == 113  # 13 % of the cells have a cliff of >= 2 levels beside them
    # the paper's Fig. 10: 48 steps (the Manhattan distance), a walk/roll/hop mix
    assert (s["steps"], s["moves"]) == (48, {"walk": 41, "roll": 2, "hop": 5})
    assert s["energy"] == pytest.approx(0.6)
    assert s["route_on_edge"] == 0 and s["route_beside_hazard"] == 7
    assert s["route_in_rim"] == 13 and s["turns"] == 7  # of 49 cells: the start's and target's surroundings
    assert s["discounted_reaches"] and s["discounted_steps"] == 48  # γ = 0.9's optimum reaches the target


def test_todays_discrete_is_unchanged_and_differs():
    old = _stats(discrete())
    # the description of today's map: 9 cells below sea level, an optimum along the rim
    # (up column 2, then along row 3: one turn, 25 of 49 cells within 3 of the edge), no hazard beside it
    assert old["below"] == 9 and old["turns"] == 1 and old["route_in_rim"] == 25
    assert old["route_beside_hazard"] == 0
    assert old["steps"] == 48 and old["energy"] == pytest.approx(0.25)
    assert not np.array_equal(discrete().levels, discrete_paper().levels)


def test_generator_reaches_the_edge_and_validates():
    # rectangles may start off the map, so edge cells change as often as interior ones (statistically)
    counts = np.zeros((30, 30))
    for seed in range(40):
        counts += discrete_paper(seed=seed).levels != 0
    edge = np.ones((30, 30), bool)
    edge[1:-1, 1:-1] = False
    assert counts[edge].mean() > 0.6 * counts[~edge].mean()
    with pytest.raises(HopperError, match="min_side"):
        discrete_paper(min_side=5, max_side=4)
    with pytest.raises(HopperError, match="down must be a probability"):
        discrete_paper(down=1.5)
