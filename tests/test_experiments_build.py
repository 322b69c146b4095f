"""experiments/build.py: conditions are told apart by their overrides (the paper's agent at two
budgets is two rows, each with its own sweep's command), labels and commands read as the runs were
made, and the README prose says what the numbers say."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from analysis.report import report
from analysis.table import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import build  # noqa: E402


def test_condition_label_names_the_agent_and_every_learning_override_but_seeds_and_logging():
    assert build.condition_label("double_dueling", "prioritized",
                                 ["+exp=terrainB", "seed=3", "progress=False", "record.mode=off"]) == \
        "the paper's agent"
    assert build.condition_label("double_dueling", "prioritized",
                                 ["+exp=terrainB", "collector.total_frames=1000000", "seed=0"]) == \
        "the paper's agent, collector.total_frames=1000000"
    assert build.condition_label("fast", "uniform", ["+exp=discrete", "agent=fast", "seed=1"]) == \
        "agent=fast (uniform replay)"
    assert build.condition_label("double_dueling", "uniform", ["+exp=terrainB", "replay=uniform"]) == \
        "agent=double_dueling (uniform replay)"


def test_sweep_command_is_the_command_line_of_the_sweep_with_its_directory_in_the_repo():
    task = ["+exp=discrete,terrainA", "seed=range(10)", "progress=false", "record.mode=off"]
    hydra = ["hydra/launcher=vectorized", "hydra.launcher.processes=2", "hydra.sweep.dir=/tmp/protocol/paper200k",
             "hydra.mode=MULTIRUN"]
    assert build.sweep_command(task, hydra, "paper200k") == (
        "python -m hopper_rl.run -m +exp=discrete,terrainA 'seed=range(10)' progress=false record.mode=off "
        "hydra/launcher=vectorized hydra.launcher.processes=2 hydra.sweep.dir=multirun/paper200k")


def test_indicator_cells_count_the_seeds_that_reached_it_and_never_fill_in():
    assert build.indicator_cell(stats([1000.0, None, 3000.0])) == "2,000 ± 1,414 (reached in 2 of 3 seeds)"
    assert build.indicator_cell(stats([None, 5000.0, None])) == "5,000 (reached in 1 of 3 seeds)"
    assert build.indicator_cell(stats([None, None])) == "not reached in any of 2 seeds"
    assert build.mean_sd([0.5, 0.0]) == "0 ± 0" and build.mean_sd([0.5, 0.0], 2) == "0.25 ± 0.35"
    assert build.mean_sd([]) == "—" and build.mean_sd([1638.0]) == "1,638"


def test_failures_prose_counts_each_way_a_greedy_path_misses():
    assert build.failures_prose({"loop": 10}, 10).startswith("all 10 loop ")
    assert build.failures_prose({"loop": 9}, 10).startswith("the other 9 loop ")
    assert build.failures_prose({"loop": 3, "hazard or cap": 2}, 6).startswith("of the other 5, 2 stop short")


def test_replace_between_rewrites_only_the_marked_part():
    text = f"head\n{build.README_BEGIN}\nold\n{build.README_END}\ntail\n"
    assert build.replace_between(text, build.README_BEGIN, build.README_END, "new\n") == \
        f"head\n{build.README_BEGIN}\nnew\n{build.README_END}\ntail\n"
    with pytest.raises(SystemExit, match="needs one"):
        build.replace_between("no markers", build.README_BEGIN, build.README_END, "new")


def _job(d: Path, overrides: list[str], seed: int, first: int | None, episodes: list[tuple[int, int]],
         agent: str = "double_dueling") -> None:
    """A finished job as the engine leaves it (summary with both gaps, episodes, evaluations)."""
    (d / ".hydra").mkdir(parents=True)
    OmegaConf.save(OmegaConf.create(overrides), d / ".hydra" / "overrides.yaml")
    config = {"seed": seed, "terrain": {"perturb": {"percent": 0}}, "env": {"num_envs": 1, "start_mode": "fixed"},
              "agent": {"gamma": 0.9}}
    OmegaConf.save(OmegaConf.create(config), d / ".hydra" / "config.yaml")
    frames = sum(s for s, _ in episodes)
    (d / "summary.json").write_text(json.dumps({
        "terrain": "B", "agent": agent, "replay": "prioritized", "seed": seed, "frames": frames,
        "episodes": len(episodes), "wall_seconds": 10.0 + seed,
        "first_success": None if first is None else {"frames": first, "episode": 1, "seconds": 1.0},
        "converged_episode": None, "optimal": False,
        "greedy": {"path": [[0, 0], [0, 1], [0, 0]], "reached": False, "energy": None, "steps": 2},
        "gaps": {"energy": None, "discounted": 0.25 * (seed + 1)},
        "oracle": {"min_energy": 0.4, "min_energy_steps": 55, "discounted_optimum": 0.01}}))
    rows = "".join(f"{i + 1},0,0,{s},0,{ok},0,0,0\n" for i, (s, ok) in enumerate(episodes))
    (d / "episodes.csv").write_text("episode,frames,seconds,steps,return,success,epsilon,loss,qtarget\n" + rows)
    (d / "evals.csv").write_text("frames,reached,energy_gap\n1000,0,\n")


def _sweep(root: Path, task: list[str], jobs: list[tuple]) -> Path:
    root.mkdir(parents=True)
    OmegaConf.save(OmegaConf.create({"hydra": {"overrides": {
        "hydra": ["hydra/launcher=vectorized", f"hydra.sweep.dir=/elsewhere/{root.name}", "hydra.mode=MULTIRUN"],
        "task": task}}}), root / "multirun.yaml")
    for i, job in enumerate(jobs):
        _job(root / str(i), *job)
    return root


def test_one_experiment_at_two_budgets_is_two_conditions_each_with_its_own_command(tmp_path):
    short = _sweep(tmp_path / "short", ["+exp=terrainB", "seed=0,1"], [
        (["+exp=terrainB", "seed=0"], 0, 120, [(1000, 0), (50, 1)]),
        (["+exp=terrainB", "seed=1"], 1, None, [(1000, 0)])])
    long = _sweep(tmp_path / "long", ["+exp=terrainB", "collector.total_frames=1000000", "seed=0"], [
        (["+exp=terrainB", "collector.total_frames=1000000", "seed=0"], 0, None, [(1000, 0)] * 3)])
    dirs, commands, skipped = build.stage([short, long], tmp_path / "staging")
    assert list(dirs) == ["terrainB"] and skipped == []
    result = report(dirs["terrainB"], tmp_path / "out", figures=False)
    conds = build.experiment_conditions("terrainB", result, commands)
    assert [(c["label"], c["n"]) for c in conds] == [
        ("the paper's agent", 2), ("the paper's agent, collector.total_frames=1000000", 1)]
    assert conds[0]["commands"] == [
        "python -m hopper_rl.run -m +exp=terrainB seed=0,1 hydra/launcher=vectorized hydra.sweep.dir=multirun/short"]
    assert conds[1]["commands"] == ["python -m hopper_rl.run -m +exp=terrainB collector.total_frames=1000000 seed=0 "
                                    "hydra/launcher=vectorized hydra.sweep.dir=multirun/long"]
    assert [c["sweeps"] for c in conds] == [["multirun/short"], ["multirun/long"]]
    # the behaviour reading (readings.py's): success rate and median steps of the last training episodes
    assert conds[0]["behaviour_success"] == [0.5, 0.0] and conds[0]["behaviour_steps"] == [525, 1000]
    text = build.describe(conds[0])
    assert "first success in 1 of 2 seeds, at 120 frames;" in text
    assert "no final greedy path reaches the target: all 2 loop" in text
    assert "no greedy path converged" in text
    assert "gap 0.375 ± 0.177" in build.comparison(conds[0])  # discounted gaps 0.25 and 0.5


def test_the_same_condition_from_two_sweeps_is_named_by_sweep_or_refused_when_its_seeds_would_count_twice(tmp_path):
    a = _sweep(tmp_path / "a", ["+exp=terrainB", "seed=0"], [(["+exp=terrainB", "seed=0"], 0, None, [(1000, 0)])])
    b = _sweep(tmp_path / "b", ["+exp=terrainB", "agent=double_dueling", "seed=0"],
               [(["+exp=terrainB", "agent=double_dueling", "seed=0"], 0, None, [(1000, 0)])])
    dirs, commands, _ = build.stage([a, b], tmp_path / "staging")
    result = report(dirs["terrainB"], tmp_path / "out", figures=False)
    assert sorted(c["label"] for c in build.experiment_conditions("terrainB", result, commands)) == [
        "the paper's agent (multirun/a)", "the paper's agent (multirun/b)"]
    # with a second agent in the input the analysis labels runs by their summaries' agent and replay,
    # which puts both sweeps' seed 0 in one group: refused, not averaged as two seeds
    c = _sweep(tmp_path / "c", ["+exp=terrainB", "agent=dqn", "seed=0"],
               [(["+exp=terrainB", "agent=dqn", "seed=0"], 0, None, [(1000, 0)], "dqn")])
    dirs, commands, _ = build.stage([a, b, c], tmp_path / "staging")
    result = report(dirs["terrainB"], tmp_path / "out", figures=False)
    with pytest.raises(SystemExit, match=r"seed\(s\) \[0\] in more than one sweep \(multirun/a, multirun/b\)"):
        build.experiment_conditions("terrainB", result, commands)


def test_runs_json_records_carry_the_behaviour_of_the_last_episodes(tmp_path):
    # verdict.py reads the behaviour from runs.json, since episodes.csv is not committed
    rows = ["episode,steps,success"] + [f"{i},{1000 if i < 150 else 50},{int(i >= 150)}" for i in range(200)]
    (tmp_path / "episodes.csv").write_text("\n".join(rows) + "\n")
    run = type("R", (), {"path": tmp_path, "summary": {"seed": 3, "run_name": "x", "frames": 10}})()
    rec = build.run_record(run)
    assert rec == {"seed": 3, "frames": 10,
                   "behaviour": {"success_last": 0.5, "median_steps_last": 525.0, "episodes_read": 100}}
