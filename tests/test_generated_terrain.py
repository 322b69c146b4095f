"""terrain=generated / +exp=generated: maps the paper never drew, from the terrain distribution's
held-out test split (issue 22 §4: the repaired agent on maps it was not tuned on)."""

from __future__ import annotations

import pytest
from helpers import compose_cfg

from hopper_rl.errors import HopperError
from hopper_rl.oracle import build_model, min_energy_path
from hopper_rl.oracle.replan import goal_reachable
from hopper_rl.terrain import make_terrain
from hopper_rl.terrain.distribution import Distribution, fingerprint, paper_fingerprints
from hopper_rl.train.engine import group_key
from hopper_rl.train.inputs import prepare


def _task(*overrides: str):
    return make_terrain(compose_cfg("+exp=generated", *overrides).terrain)


def test_the_config_draws_the_distributions_test_task():
    # the config is the API's draw: test split, 30 x 30, the oracle's acceptance (round trip); task
    # 1's first drawn start/goal pair is unreachable, so only the oracle's acceptance gives this task
    for i in (0, 1):
        t = _task(f"terrain.index={i}")
        ref = Distribution(seed=0).draw("test", i, goal_reachable, height=30, width=30)
        assert fingerprint(t.levels) == fingerprint(ref.levels)
        assert (t.start, t.goal) == (ref.start, ref.goal) and t.name == f"test{i}-{ref.name}"
        assert t.levels.shape == (30, 30)
        assert abs(t.start[0] - t.goal[0]) + abs(t.start[1] - t.goal[1]) >= 8
        assert min_energy_path(build_model(t)) is not None  # the oracle reaches the goal


def test_indices_seeds_and_families_give_other_maps_never_the_papers():
    prints = {fingerprint(_task(f"terrain.index={i}").levels) for i in range(6)}
    assert len(prints) == 6 and not prints & paper_fingerprints()
    assert fingerprint(_task("terrain.seed=1").levels) not in prints  # another distribution seed
    walls = _task("terrain.family=walls", "terrain.index=2")
    assert walls.name.startswith("test2-walls-30x30")
    train = _task("terrain.split=train")  # the other split: pre-training's stream, not the test one
    assert fingerprint(train.levels) not in prints


def test_a_given_start_or_goal_replaces_the_drawn_one():
    drawn = _task("terrain.index=1")
    moved = _task("terrain.index=1", f"terrain.start=[{drawn.goal[0]},{drawn.goal[1] - 1}]")
    assert fingerprint(moved.levels) == fingerprint(drawn.levels) and moved.goal == drawn.goal
    assert moved.start == (drawn.goal[0], drawn.goal[1] - 1)


@pytest.mark.parametrize(("override", "words"), [
    ("terrain.index=-1", "terrain.index must be an integer >= 0"),
    ("terrain.family=dunes", "terrains.families must be a non-empty subset"),
    ("terrain.split=val", "split must be one of"),
])
def test_bad_settings_are_one_line_errors(override, words):
    with pytest.raises(HopperError, match=words) as err:
        _task(override)
    assert "\n" not in str(err.value)


def test_generated_maps_train_as_one_vectorised_group():
    # their configs differ only in the map, so hydra/launcher=vectorized groups them together
    a, b = (compose_cfg("+exp=generated", f"terrain.index={i}", "+preset=repaired") for i in (0, 3))
    assert group_key(a) == group_key(b)
    assert prepare(a).terrain.name.startswith("test0-")
