"""experiments/mechanism/q_trace.py: the learned Q against the oracle's Q* over training.

- On a 2 x 3 map small enough to solve by hand, the Q* it compares with is the oracle's exact
  optimum, and the first wrong route step, its Q* gap and the learned error are the hand values.
- The snapshot mechanism (periodic checkpoints, the writer wrapped) gives the networks of the run
  itself: the same run without it ends bit-identical, and each snapshot is the network the
  engine's own greedy evaluation used at that frame.
- The Rerun recording reads back: learned V and V* per snapshot on the ``frame`` timeline, and the
  first wrong cell.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import TINY, compose_cfg

from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.env.rules import Rewards
from hopper_rl.record import readback
from hopper_rl.record.geometry import cell_centres
from hopper_rl.terrain import Terrain
from hopper_rl.train import engine
from hopper_rl.train.inputs import prepare

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "experiments" / "mechanism"))
import q_trace  # noqa: E402

# Row 0 is the route: start (0, 0) at level 0, a hop up to (1, 0) at level 1, a walk into the goal
# (2, 0). Row 1 is a wall of level 5: stepping down into it is a hazard (-5, terminal).
LEVELS = np.array([[0, 1, 1], [5, 5, 5]])
START, GOAL = (0, 0), (2, 0)
UP, DOWN, LEFT, RIGHT = range(4)
# Q* by hand (γ = 0.9, walk 0, hop -0.1, roll -0.05, goal +10, hazard -5; off the map: stay, a walk):
#   (1, 0): right enters the goal: 10; up stays: 0.9 * 10 = 9; left rolls: -0.05 + 0.9 * 8.9 = 7.96
#   (0, 0): right hops: -0.1 + 0.9 * 10 = 8.9; up and left stay: 0.9 * 8.9 = 8.01
Q_START = [8.01, -5.0, 8.01, 8.9]
Q_MIDDLE = [9.0, -5.0, 7.96, 10.0]


def _problem() -> q_trace.Problem:
    terrain = Terrain(LEVELS, START, GOAL, name="hand")
    env = HopperEnv(terrain, observation="vertices")
    return q_trace.make_problem("hand", terrain, Rewards(), 0.9, "blocked", env, compose_cfg().agent)


def test_q_star_and_the_first_wrong_step_on_a_hand_solved_map(tmp_path):
    p = _problem()
    # the problem the script builds from a run's config is the same MDP (its rewards and γ)
    (tmp_path / "hand.csv").write_text("0,1,1\n5,5,5\n")
    cfg = compose_cfg("terrain=file", f"terrain.path={tmp_path / 'hand.csv'}", "terrain.start=[0,0]",
                      "terrain.goal=[2,0]")
    np.testing.assert_allclose(q_trace.problem_for(cfg, "hand").q_star, p.q_star, rtol=0, atol=1e-12)
    start, middle = p.terrain.index(START), p.terrain.index((1, 0))
    np.testing.assert_allclose(p.q_star[start], Q_START, rtol=0, atol=1e-9)
    np.testing.assert_allclose(p.q_star[middle], Q_MIDDLE, rtol=0, atol=1e-9)
    assert p.discounted.path == [START, (1, 0), GOAL] and p.min_energy.path == [START, (1, 0), GOAL]

    exact = q_trace.trace(p, p.q_star.copy())
    assert exact["v_rmse"] == 0.0 and exact["reaches_goal"]
    assert exact["routes"]["discounted"]["first_wrong"] is None and exact["routes"]["discounted"]["wrong"] == 0
    rows = exact["routes"]["discounted"]["rows"]
    assert [r["action"] for r in rows] == [RIGHT, RIGHT]
    assert rows[0]["decision_gap"] == pytest.approx(8.9 - 8.01, abs=1e-9)
    assert rows[1]["decision_gap"] == pytest.approx(10.0 - 9.0, abs=1e-9)

    # learned: up at the start looks 0.05 better than the hop; Q* says it is 0.89 worse
    q = p.q_star.copy()
    q[start, UP] = 8.95
    t = q_trace.trace(p, q)
    fw = t["routes"]["discounted"]["first_wrong"]
    assert (fw["step"], fw["to_goal"], fw["cell"], fw["greedy"]) == (0, 2, [0, 0], UP)
    assert fw["q_star_gap"] == pytest.approx(8.9 - 8.01, abs=1e-9)
    assert fw["error_max"] == pytest.approx(8.95 - 8.01, abs=1e-9)
    assert fw["learned_margin"] == pytest.approx(8.95 - 8.9, abs=1e-9)
    cells = LEVELS.size - 1  # the goal is left out: nobody acts there
    assert t["v_rmse"] == pytest.approx(math.sqrt(0.05 ** 2 / cells), abs=1e-12)
    assert not t["reaches_goal"]

    # learned: right at the start, then left (rolling back) at (1, 0): wrong one step on, 2.04 worse
    q = p.q_star.copy()
    q[middle, LEFT] = 10.5
    fw = q_trace.trace(p, q)["routes"]["min_energy"]["first_wrong"]
    assert (fw["step"], fw["to_goal"], fw["cell"], fw["greedy"]) == (1, 1, [1, 0], LEFT)
    assert fw["q_star_gap"] == pytest.approx(10.0 - 7.96, abs=1e-9)
    assert fw["error_max"] == pytest.approx(10.5 - 7.96, abs=1e-9)


def test_first_wrong_is_the_first_step_from_the_start_that_is_not_optimal():
    rows = [{"step": i, "optimal": ok} for i, ok in enumerate([True, True, False, True, False])]
    assert q_trace.first_wrong(rows)["step"] == 2
    assert q_trace.first_wrong([{"step": 0, "optimal": True}]) is None
    # an action tied with the best (within the oracle's 1e-9) is optimal, not wrong
    p = _problem()
    q = p.q_star.copy()
    start = p.terrain.index(START)
    q[start] = [0.0, 0.0, 0.0, 1.0]
    # a tie at the start, within the oracle's 1e-9 (Q* edited for this check only)
    p.q_star[start, UP] = p.q_star[start, RIGHT] - 5e-10
    q[start, UP] = 2.0
    assert q_trace.trace(p, q)["routes"]["discounted"]["first_wrong"] is None


def _evals(run_dir: Path) -> list[dict]:
    with (run_dir / engine.EVALS_CSV).open() as f:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(f)]


def test_snapshots_are_the_run_s_own_networks(tmp_path):
    """Two seeds on the 6 x 6 map, 2 000 frames, a snapshot every 500."""
    torch.set_num_threads(1)
    over = [*TINY, "collector.total_frames=2000", "eval.every_frames=500"]
    cfgs = [compose_cfg(*over, f"seed={s}", "checkpoint.every_frames=500") for s in (0, 1)]
    dirs = [tmp_path / "snap" / f"s{s}" for s in (0, 1)]
    snaps = q_trace.train_with_snapshots(cfgs, dirs)
    assert engine.atomic_save.__module__ == "hopper_rl.train.checkpoint"  # the writer is put back
    assert [[(s.frames, s.status) for s in k] for k in snaps] == [[(500, "periodic"), (1000, "periodic"),
                                                                  (1500, "periodic"), (2000, "finished")]] * 2
    # the same group trained directly, without periodic checkpoints or the wrapper
    direct = [compose_cfg(*over, f"seed={s}") for s in (0, 1)]
    ddirs = [tmp_path / "direct" / f"s{s}" for s in (0, 1)]
    for d in ddirs:
        d.mkdir(parents=True)
    engine.train_group([engine.Job(c, d, d.name, prepare(c)) for c, d in zip(direct, ddirs, strict=True)])
    for k in range(2):
        final = torch.load(ddirs[k] / engine.CHECKPOINT, weights_only=True)["qnet"]
        for name, w in final.items():
            assert torch.equal(w, snaps[k][-1].qnet[name]), name
        assert _evals(dirs[k]) == _evals(ddirs[k])
        # each snapshot is the network the engine's evaluation used at that frame: the same greedy
        # path, and V(start) moves between snapshots by the evaluation's logged value_change
        p = q_trace.problem_for(cfgs[k], "tiny")
        qs = [q_trace.learned_q(p, s.qnet) for s in snaps[k]]
        traces = [q_trace.trace(p, q) for q in qs]
        assert q_trace.check_against_evals(traces, [s.frames for s in snaps[k]], dirs[k]) == 0
        logged = {int(r["frames"]): float(r["value_change"]) for r in _evals(dirs[k])}
        starts = [t["v_start"] for t in traces]
        for i in (1, 2, 3):
            assert abs(starts[i] - starts[i - 1]) == pytest.approx(logged[500 * (i + 1)], abs=1e-5)
        assert len({round(v, 9) for v in starts}) == 4  # four different networks, not one four times


def test_recording_reads_back(tmp_path):
    p = _problem()
    start = p.terrain.index(START)
    right = p.q_star.copy()
    wrong = p.q_star.copy()
    wrong[start, UP] = 9.5
    traces = [q_trace.trace(p, q) for q in (wrong, right)]
    result = {"map": "hand", "frames": [100, 200], "oracle": q_trace.oracle_summary(p),
              "seeds": [{"seed": 3, "traces": traces, "v": [q.max(axis=1).tolist() for q in (wrong, right)]}]}
    path = tmp_path / "q.rrd"
    q_trace.record([result], {"hand": p}, path)
    values = readback.component_values(path, "hand/seed3/learned/values", "Tensor:data", "frame")
    assert [t for t, _ in values] == [100, 200]
    for (_, v), q in zip(values, (wrong, right), strict=True):
        assert v[0]["shape"] == [2, 3]
        np.testing.assert_allclose(v[0]["buffer"], q.max(axis=1), rtol=1e-6)
    oracle = readback.component_values(path, "hand/oracle/values", "Tensor:data")
    np.testing.assert_allclose(oracle[0][1][0]["buffer"], p.q_star.max(axis=1), rtol=1e-6)
    # the first wrong cell at frame 100 (the start), none at 200
    marks = readback.component_values(path, "hand/seed3/learned/first_wrong/discounted", "Points2D:positions",
                                      "frame")
    assert [(t, v) for t, v in marks if v] == [(100, cell_centres([START]).tolist())]
    assert [t for t, _ in readback.component_values(path, "hand/seed3/learned/value", "Image:buffer", "frame")] == [
        100, 200]
    strips = readback.component_values(path, "hand/oracle/route/discounted", "LineStrips2D:strips")
    assert readback.cells_of(strips[0][1][0]) == [START, (1, 0), GOAL]
    rmse = readback.scalars(path, "hand/seed3/metrics/v_rmse", "frame")
    assert rmse == [(100, pytest.approx(traces[0]["v_rmse"])), (200, 0.0)]
