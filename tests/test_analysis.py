"""``python -m analysis``: its table holds the runs' own numbers, it reports failed and missing jobs
instead of crashing, and it refuses a bad path with one line. Runs are trained in-process on the
tiny map and laid out as Hydra lays out a sweep (test_sweep.py runs real launchers)."""

from __future__ import annotations

import json
import shutil
import statistics
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from conftest import run_module
from helpers import TINY, compose_cfg
from omegaconf import OmegaConf

from analysis.report import report
from analysis.table import PAPER_TABLE3, fmt_stats, stats
from hopper_rl.record.colours import level_colours
from hopper_rl.terrain import make_terrain
from hopper_rl.train.engine import train

# agent=tabular cut down for a test: reaches the tiny map's optimum in a few seconds
FAST_TINY = ["agent=tabular", "env.num_envs=64", "eval.every_frames=1024", "agent.batch_size=256", "replay.size=20000"]


def make_job(path: Path, overrides: list[str], train_it: bool = True) -> dict | None:
    """One job directory as Hydra writes it: .hydra/{config,overrides}.yaml, then the run's files."""
    cfg = compose_cfg(*TINY, *overrides)
    (path / ".hydra").mkdir(parents=True)
    OmegaConf.save(cfg, path / ".hydra" / "config.yaml")
    OmegaConf.save(OmegaConf.create(overrides), path / ".hydra" / "overrides.yaml")
    return train(cfg, path, " ".join(overrides)) if train_it else None


def write_multirun_yaml(sweep: Path, task: list[str]) -> None:
    OmegaConf.save(OmegaConf.create({"hydra": {"overrides": {"task": task}, "sweeper": {"params": None}}}),
                   sweep / "multirun.yaml")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A 2-seed sweep of agent=tabular on the tiny map, job 2 failed (no summary), job 3 never started."""
    root = tmp_path_factory.mktemp("sweep")
    summaries = [make_job(root / str(i), [*FAST_TINY, f"seed={i}"]) for i in range(2)]
    make_job(root / "2", [*FAST_TINY, "seed=2"], train_it=False)
    write_multirun_yaml(root, [*FAST_TINY, "seed=0,1,2,3"])
    return root, summaries


@pytest.fixture(scope="module")
def analysed(sweep, tmp_path_factory):
    root, summaries = sweep
    out = tmp_path_factory.mktemp("analysis")
    return report(root, out), out, summaries


def test_table_values_are_the_runs_metrics(analysed):
    result, out, summaries = analysed
    rows = json.loads((out / "table3.json").read_text())["rows"]
    assert len(rows) == 1 and rows[0]["seeds"] == [0, 1]
    ind = rows[0]["indicators"]
    frames = [float(s["first_success"]["frames"]) for s in summaries]
    seconds = [float(s["first_success"]["seconds"]) for s in summaries]
    episodes = [float(s["converged_episode"]) for s in summaries]
    assert ind["frames"]["values"] == frames and ind["seconds"]["values"] == seconds
    assert ind["episode"]["values"] == episodes
    assert ind["frames"]["mean"] == pytest.approx(statistics.fmean(frames))
    assert ind["episode"]["sd"] == pytest.approx(statistics.stdev(episodes))
    assert rows[0]["frames_run"]["values"] == [float(s["frames"]) for s in summaries]
    assert rows[0]["optimal"] == sum(s["optimal"] for s in summaries) == 2
    # the Markdown cells, rebuilt from the summaries alone
    md = (out / "table3.md").read_text()
    mean, sd = statistics.fmean(frames), statistics.stdev(frames)
    assert f"| {mean:.0f} ± {sd:.0f} (n=2) |" in md
    mean, sd = statistics.fmean(episodes), statistics.stdev(episodes)
    assert f"| {mean:.0f} ± {sd:.0f} (n=2) |" in md
    assert "| 2 of 2 | 2 of 2 |" in md  # greedy path reaches the goal / min-energy optimal


def test_failed_and_missing_jobs_are_reported(analysed):
    result, out, _ = analysed
    problems = {p.job: p.reason for p in result["problems"]}
    assert set(problems) == {"2", "3"}
    assert "no summary.json" in problems["2"] and "missing" in problems["3"]
    text = (out / "report.md").read_text()
    assert "2 finished run(s) of 4 expected" in text and "job `2`" in text and "job `3`" in text


def test_figures_are_written_and_show_the_map(analysed, sweep):
    result, out, summaries = analysed
    names = {f.name.split("__")[-1] for f in result["figures"]}
    assert names == {"levels.png", "terrain3d.png", "paths.png", "steps.png", "qtarget.png", "energy_gap.png"}
    for f in result["figures"]:
        assert f.stat().st_size < 300_000 and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    levels_png = next(f for f in result["figures"] if f.name.endswith("__levels.png"))
    image = (mpimg.imread(levels_png)[..., :3] * 255).round().astype(int).reshape(-1, 3)
    terrain = make_terrain(compose_cfg(*TINY).terrain)
    seen = {tuple(c) for c in image}
    for colour in {tuple(int(v) for v in c) for c in level_colours(terrain.levels).reshape(-1, 3)}:
        assert colour in seen  # every level of the map is drawn in the recordings' palette
    for f in result["figures"]:
        assert f.parent == out


def test_null_indicators_are_counted_never_filled_in(sweep, tmp_path):
    root, summaries = sweep
    for i in range(2):
        shutil.copytree(root / str(i), tmp_path / str(i))
    s = json.loads((tmp_path / "1" / "summary.json").read_text())
    s["first_success"], s["converged_episode"] = None, None
    (tmp_path / "1" / "summary.json").write_text(json.dumps(s))
    result = report(tmp_path, tmp_path / "out", figures=False)
    ind = result["rows"][0]["indicators"]
    assert ind["frames"]["values"] == [float(summaries[0]["first_success"]["frames"]), None]
    assert ind["frames"]["mean"] == summaries[0]["first_success"]["frames"]
    md = (tmp_path / "out" / "table3.md").read_text()
    assert "(reached 1 of 2 seeds; mean over those)" in md
    assert fmt_stats(stats([None, None]), "frames") == "not reached (0 of 2 seeds)"


def test_perturbed_B_rows_carry_the_papers_values(sweep, tmp_path):
    # A tiny run relabelled as terrain B with 2 % perturbed: the row shows Table 3's 2 % values
    root, _ = sweep
    shutil.copytree(root / "0", tmp_path / "0")
    cfg = OmegaConf.load(tmp_path / "0" / ".hydra" / "config.yaml")
    cfg.terrain = compose_cfg("+exp=perturb2pct").terrain
    OmegaConf.save(cfg, tmp_path / "0" / ".hydra" / "config.yaml")
    s = json.loads((tmp_path / "0" / "summary.json").read_text())
    s["terrain"] = "B+2%"
    (tmp_path / "0" / "summary.json").write_text(json.dumps(s))
    result = report(tmp_path / "0", tmp_path / "out", figures=False)
    assert result["rows"][0]["paper"] == PAPER_TABLE3[2]
    md = (tmp_path / "out" / "table3.md").read_text()
    assert "| 109978 |" in md and "| 236.0 |" in md and "| 4720 |" in md


def test_single_run_directory(sweep, tmp_path):
    root, summaries = sweep
    result = report(root / "0", tmp_path, figures=False)
    assert result["collection"].kind == "run" and not result["problems"]
    assert result["rows"][0]["indicators"]["episode"]["values"] == [float(summaries[0]["converged_episode"])]
    gap = summaries[0]["greedy"]["energy"] - summaries[0]["oracle"]["min_energy"]
    assert result["rows"][0]["final_energy_gap"]["values"] == [pytest.approx(gap)]


@pytest.mark.parametrize("kind", ["missing", "file", "empty"])
def test_bad_path_is_one_line_exit_2(tmp_path, kind):
    path = tmp_path / "nope"
    if kind == "file":
        path.write_text("x")
    elif kind == "empty":
        path.mkdir()
    r = run_module("analysis", str(path))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in r.stderr


def test_energy_gap_series_matches_evals(sweep):
    # the new figure's data: evals.csv's energy_gap is the greedy energy minus the oracle minimum
    root, summaries = sweep
    import csv

    with (root / "0" / "evals.csv").open() as f:
        rows = list(csv.DictReader(f))
    last = rows[-1]
    assert int(last["reached"]) == 1
    assert float(last["energy_gap"]) == pytest.approx(float(last["energy"]) - summaries[0]["oracle"]["min_energy"])
    assert np.isclose(float(last["energy_gap"]), 0.0)  # the tiny map's run ends optimal


def test_table_carries_both_gaps_of_each_seed(analysed):
    result, out, summaries = analysed
    row = json.loads((out / "table3.json").read_text())["rows"][0]
    assert row["final_discounted_gap"]["values"] == [s["gaps"]["discounted"] for s in summaries]
    assert row["final_energy_gap"]["values"] == [s["gaps"]["energy"] for s in summaries]
    d = [s["gaps"]["discounted"] for s in summaries]
    md = (out / "table3.md").read_text()
    assert "| energy gap (reached) | discounted gap |" in md
    assert f"| 0.000 ± 0.000 | {statistics.fmean(d):.3f} ± {statistics.stdev(d):.3f} |" in md


def test_rolling_median_is_the_median_of_each_episodes_last_window():
    from analysis.figures import rolling_median, rolling_window

    y = np.array([1000.0, 50, 1000, 50, 50, 1000, 50])
    # a growing window at the start, then the last 3: the median drops only once most episodes succeed
    assert rolling_median(y, 3).tolist() == [1000.0, 525.0, 1000.0, 50.0, 50.0, 50.0, 50.0]
    assert rolling_median(y[:2], 3).tolist() == [1000.0, 525.0]
    assert rolling_median(y, 1).tolist() == y.tolist()
    assert (rolling_window(300), rolling_window(12_000)) == (25, 120)


def test_episode_figure_draws_seed_medians_under_the_band_and_the_papers_reading(tmp_path):
    # three seeds of unequal length, read back from the drawn figure: one thin line per seed (its
    # rolling median), the bold median across seeds only while at least half of them run, the
    # paper's reading and ours in the text panel, and one small panel per seed
    import matplotlib.pyplot as plt

    import analysis.figures as F

    class R:
        def __init__(self, seed, steps):
            self.seed = seed
            self.episodes = {"steps": np.array(steps, dtype=float), "success": (np.array(steps) < 100).astype(int)}

    runs = [R(0, [1000.0] * 30), R(1, [1000.0] * 10 + [50.0] * 30), R(2, [50.0] * 50)]
    saved = {}
    real_save = F._save
    F._save = lambda fig, path: saved.setdefault("fig", fig) and path
    try:
        F.fig_episode_metric(runs, "steps", "steps", tmp_path / "s.png", "t", reading="Fig. 20 says so", optimum=55.0)
    finally:
        F._save = real_save
    fig = saved["fig"]
    main, text, *panels = fig.axes
    lines = main.get_lines()
    seeds = [ln for ln in lines if ln.get_label().startswith("seed ")]
    assert [ln.get_label() for ln in seeds] == ["seed 0", "seed 1", "seed 2"]
    assert seeds[1].get_ydata().tolist() == F.rolling_median(runs[1].episodes["steps"], 25).tolist()
    bold = next(ln for ln in lines if ln.get_label().startswith("median over seeds"))
    assert len(bold.get_xdata()) == 40  # episodes 41-50: only seed 2 runs, under half of the 3
    want = np.median(np.stack([F.rolling_median(r.episodes["steps"], 25)[:30] for r in runs]), axis=0)
    assert bold.get_ydata()[:30].tolist() == want.tolist()
    assert any(list(ln.get_ydata()) == [55.0, 55.0] for ln in lines)  # the optimum, dashed
    words = text.texts[0].get_text()
    assert words.startswith("Paper: Fig. 20 says so") and "Here: 3 seed(s), 30–50 episodes" in words
    assert "a successful episode (dotted line) in 2 of 3" in words
    assert [ax.get_title() for ax in panels] == ["seed 0", "seed 1", "seed 2"]
    plt.close(fig)
