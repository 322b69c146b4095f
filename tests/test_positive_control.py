"""experiments/positive_control: the start cells lie d oracle steps before terrain B's goal, and
build.py's table counts what the jobs' summary.json and episodes.csv say."""

from __future__ import annotations

import csv
import importlib.util
import json
import sys
from pathlib import Path

import pytest
import yaml

from hopper_rl.errors import HopperError
from hopper_rl.plan import plan

HERE = Path(__file__).resolve().parents[1] / "experiments" / "positive_control"


def _load(name: str, file: Path):
    """Import an experiment script under its own name (tests/test_experiments_build.py imports another ``build``)."""
    spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


starts = _load("positive_control_starts", HERE / "starts.py")
build = _load("positive_control_build", HERE / "build.py")


@pytest.fixture(scope="module")
def cfg_b():
    return starts.compose_exp()


@pytest.mark.parametrize("d", [1, 5, 10, 20, 30, 54])
def test_start_cell_has_a_d_step_oracle_plan_to_the_goal(cfg_b, d):
    x, y = starts.start_cell(d, cfg_b)
    # as `python -m hopper_rl.plan +exp=terrainB terrain.start=[x,y]` composes and prints it
    out = plan(starts.compose_exp(["+exp=terrainB", f"terrain.start=[{x},{y}]"]))
    assert out["min_energy"]["steps"] == d
    assert out["min_energy"]["path"][0] == [x, y]
    assert out["min_energy"]["path"][-1] == list(cfg_b.terrain.goal)
    # and that plan is the tail of the route from B's own start
    assert out["min_energy"]["path"] == [list(c) for c in starts.route(cfg_b)[-1 - d:]]


def test_start_cell_at_the_route_length_is_the_original_start(cfg_b):
    assert len(starts.route(cfg_b)) - 1 == 55
    assert starts.start_cell(55, cfg_b) == tuple(cfg_b.terrain.start) == (4, 27)
    assert starts.start_cell(55) == (4, 27)  # composes +exp=terrainB itself


@pytest.mark.parametrize("d", [56, 100, 0, -1])
def test_start_cell_beyond_the_route_is_an_error(cfg_b, d):
    with pytest.raises(HopperError, match="d must be in 1..55"):
        starts.start_cell(d, cfg_b)


def _fake_job(job_dir: Path, *, seed: int, gamma: float, start: list[int], d: int, reached: bool, optimal: bool,
              first: int | None, success: list[int], ever: bool | None = None, frames: int = 60000) -> None:
    """A job directory as a vectorised positive-control sweep writes it (the keys build.py reads)."""
    (job_dir / ".hydra").mkdir(parents=True)
    (job_dir / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(
        ["+exp=terrainB", f"seed={seed}", f"agent.gamma={gamma}", f"terrain.start=[{start[0]},{start[1]}]",
         f"collector.total_frames={frames}", "record.mode=off", "progress=False"]))
    route = [start] + [[start[0], start[1] - k] for k in range(1, d + 1)]
    summary = {
        "run_name": f"+exp=terrainB,agent.gamma={gamma},seed={seed}", "terrain": "B", "agent": "double_dueling",
        "replay": "prioritized", "seed": seed, "frames": frames, "episodes": len(success), "updates": 59800,
        "wall_seconds": 300.0, "frames_per_second": 200.0, "stopped_early": False,
        "first_success": None if first is None else {"frames": first, "episode": 3, "seconds": 1.0},
        "converged_episode": None,
        "greedy": {"path": route if reached else route[:2], "reached": reached, "energy": 0.1 if reached else None,
                   "steps": d if reached else 1, "discounted_return": 0.0, "episode_return": 0.0},
        "optimal": optimal, "steps_ratio": 1.0 if reached else None,
        "gaps": {"energy": 0.0 if optimal else (0.15 if reached else None), "discounted": 0.0 if reached and not optimal
                 else 0.1},
        "oracle": {"min_energy": 0.1, "min_energy_steps": d, "min_energy_path": route,
                   "discounted_optimum": 1.0, "discounted_reaches_goal": True},
        "resumes": 0, "stop_rule": "stable", "fixed_point": None,
        "vectorized": {"agents": 2, "aggregate_frames_per_second": 4000.0},
    }
    (job_dir / "summary.json").write_text(json.dumps(summary))
    ever = reached if ever is None else ever  # a greedy evaluation reached the goal (the first of two)
    with (job_dir / "evals.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "frames", "seconds", "reached", "energy", "steps", "discounted_return", "energy_gap",
                    "value_change", "path"])
        for i in (1, 2):
            w.writerow([i, 1000 * i, 1.0 * i, int(ever and i == 1), "", 3, 0.0, "", 0.1, "[[0, 0]]"])
    with (job_dir / "episodes.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "frames", "seconds", "steps", "return", "success", "epsilon", "loss", "qtarget"])
        for i, s in enumerate(success, 1):
            w.writerow([i, 100 * i, 0.1 * i, 100, 10.0 if s else -1.0, s, 0.1, 0.5, 1.0])


def test_build_tables_a_fake_sweep(tmp_path):
    sweeps = tmp_path / "multirun" / "positive_control"
    # seed 0: greedy path optimal, first success at frame 300, 10 episodes, the last 2 (20 %): 0, 1
    _fake_job(sweeps / "g0.9" / "0", seed=0, gamma=0.9, start=[21, 9], d=10, reached=True, optimal=True,
              first=300, success=[0, 0, 1, 0, 0, 1, 0, 1, 0, 1])
    # seed 1: first success at 700, a greedy path that reached the goal once and was lost; 7 episodes, the last
    # ceil(1.4) = 2: 0, 0
    _fake_job(sweeps / "g0.9" / "1", seed=1, gamma=0.9, start=[21, 9], d=10, reached=False, optimal=False,
              first=700, success=[0, 0, 1, 0, 0, 0, 0], ever=True)
    # seed 3: never succeeds, never reaches; 5 episodes, the last one: 0
    _fake_job(sweeps / "g0.9" / "3", seed=3, gamma=0.9, start=[21, 9], d=10, reached=False, optimal=False,
              first=None, success=[0] * 5)
    # seed 2: reaches, not optimal, first success at 1500, the last 1 of 5 episodes: 1
    _fake_job(sweeps / "g0.9" / "2", seed=2, gamma=0.9, start=[21, 9], d=10, reached=True, optimal=False,
              first=1500, success=[0, 0, 0, 0, 1])
    # seed 0 at gamma 0.99: reaches, not optimal, first success at 900, last 1 of 4 episodes: 1 of 1
    _fake_job(sweeps / "g0.99" / "0", seed=0, gamma=0.99, start=[21, 9], d=10, reached=True, optimal=False,
              first=900, success=[1, 0, 0, 1])
    (sweeps / "g0.99" / "1" / ".hydra").mkdir(parents=True)  # started, never finished: no summary.json
    (sweeps / "g0.99" / "1" / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(["seed=1"]))
    (sweeps / "commands.json").write_text(json.dumps([
        {"gamma": 0.9, "sweep_dir": "multirun/positive_control/g0.9", "command": "nice -n 19 python -m hopper_rl.run",
         "rc": 0, "wall_seconds": 12.0, "finished_utc": "2026-12-20 17:00:00"}]))
    out = tmp_path / "out"
    cells = build.build(sweeps, out, root_label="multirun/positive_control")

    assert set(cells) == {(10, 0.9), (10, 0.99)}
    c = cells[10, 0.9]
    assert (c.n, c.reached, c.optimal) == (4, 2, 1)
    assert c.tail_success == pytest.approx(1.5 / 4) and (c.tail_min, c.tail_max) == (0.0, 1.0)
    assert (c.first_k, c.first_median) == (3, 700)  # median of 300, 700 and 1500; the seed without one left out
    assert c.ever_reached == 3  # seeds 0, 1 and 2: a greedy evaluation that reached the goal
    assert c.gamma_optimal == 1  # seed 2: discounted gap 0 (the γ-optimum), seed 0's min-energy path is not
    c = cells[10, 0.99]
    assert (c.n, c.reached, c.optimal, c.tail_success, c.first_k, c.first_median) == (1, 1, 0, 1.0, 1, 900)
    assert c.gamma_optimal == 1

    text = (out / "README.md").read_text()
    # d, start, γ, the oracle's γ-optimum, reached at some evaluation, final path reaches, γ-optimal, min-energy
    # optimal, energy above the minimum, behaviour success, first success
    assert ("| 10 | [21, 9] | 0.9 | 8, 0.25 | 3/4 | 2/4 | 1/4 | 1/4 | 0.075 [0.15] | 0.38 [0.00, 1.00] | 700 (3/4) |"
            in text)
    assert ("| 10 | [21, 9] | 0.99 | 8, 0.25 | 1/1 | 1/1 | 1/1 | 0/1 | 0.15 [0.15] | 1.00 [1.00, 1.00] | 900 (1/1) |"
            in text)
    assert "g0.99/1" in text  # the unfinished job is listed
    assert "**Reduced from the issue's grid.**" in text and "full grid" not in text  # 4 seeds x 60 000 frames
    assert "nice -n 19 python -m hopper_rl.run" in text
    assert "/tmp" not in text and str(tmp_path) not in text  # no path outside the repo
    assert (out / "convergence.png").stat().st_size > 0


def test_a_grid_of_ten_seeds_at_200k_frames_is_called_the_full_grid(tmp_path):
    sweeps = tmp_path / "multirun" / "pc"
    for seed in range(10):
        _fake_job(sweeps / "g0.9" / str(seed), seed=seed, gamma=0.9, start=[21, 9], d=10, reached=True,
                  optimal=True, first=300, success=[1] * 5, frames=200_000)
    build.build(sweeps, tmp_path / "out", root_label="multirun/pc")
    text = (tmp_path / "out" / "README.md").read_text()
    assert "**The issue's full grid**: 10 seeds × 200 000 frames per (d, γ) (2.0 M frames)" in text
    assert "Reduced from the issue's grid" not in text


def test_tail_success_is_the_last_fifth_of_the_episodes_at_least_one(tmp_path):
    f = tmp_path / "episodes.csv"
    f.write_text("episode,success\n" + "".join(f"{i},{s}\n" for i, s in enumerate([1, 1, 1, 0, 1, 0], 1)))
    assert build.tail_success(f) == pytest.approx(0.5)  # ceil(1.2) = 2 episodes: 1, 0
    f.write_text("episode,success\n1,1\n")
    assert build.tail_success(f) == 1.0
