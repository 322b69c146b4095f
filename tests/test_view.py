"""``python -m analysis.view``: a real sweep written as one Rerun recording, read back entity by
entity (one entity per job and metric, one row per episode, values equal to the job's CSV logs),
plus the median band across seeds, the final greedy paths on the level map, and bad input."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import run_module
from helpers import TINY

from analysis.load import slug
from analysis.view import SUCCESS_WINDOW
from hopper_rl.record.readback import cells_of, component_values, row_counts, scalars

FAST_TINY = ["agent=tabular", "env.num_envs=64", "eval.every_frames=1024", "agent.batch_size=256", "replay.size=20000",
             "record.mode=off", "progress=false"]
# Hydra's job order follows the overrides' first appearance: terrain.start (in TINY), off_map, seed.
# Jobs with start [0,2] fail (walled in).
JOBS = [(off, start, seed) for start in ("[0,5]", "[0,2]") for off in ("blocked", "hazard") for seed in (0, 1)]
GOOD = [i for i, (_, start, _) in enumerate(JOBS) if start == "[0,5]"]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("view") / "sweep"
    r = run_module("hopper_rl.run", "-m", *TINY, *FAST_TINY, "env.off_map=blocked,hazard",
                   "terrain.start=[0,5],[0,2]", "seed=0,1", f"hydra.sweep.dir={d}", timeout=600)
    assert r.returncode == 2, r.stderr[-2000:]  # the walled-in jobs failed on bad input
    return d


@pytest.fixture(scope="module")
def viewed(sweep) -> tuple[Path, object]:
    out = sweep.parent / "all.rrd"
    r = run_module("analysis.view", str(sweep), "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    return out, r


def _read_csv(path: Path) -> tuple[dict[str, np.ndarray], None]:
    """Numeric columns of a run's CSV log (empty cells: NaN), read independently of analysis.load."""
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    cols = {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows]) for k in rows[0] if k != "path"}
    return cols, None


def condition(i: int) -> str:
    return slug(f"env.off_map={JOBS[i][0]}")


def test_one_entity_per_job_with_a_row_per_episode(sweep, viewed):
    out, r = viewed
    assert f"wrote {out}" in r.stdout and f"rerun {out}" in r.stdout
    assert "4 job(s) in 2 condition(s)" in r.stdout
    # the failed jobs are reported and left out
    for i in set(range(len(JOBS))) - set(GOOD):
        assert f"warning: job {i}: failed: goal [0, 0] is unreachable from start [0, 2]" in r.stderr
    counts = row_counts(out)
    for metric in ("steps", "qtarget", "success_rate", "energy_gap"):
        jobs = sorted(k for k in counts if k.startswith(f"/{metric}/") and "/job_" in k)
        assert jobs == sorted(f"/{metric}/{condition(i)}/job_{i}" for i in GOOD), metric
    for i in GOOD:
        ep, _ = _read_csv(sweep / str(i) / "episodes.csv")
        n = len(ep["episode"])
        assert n == json.loads((sweep / str(i) / "summary.json").read_text())["episodes"] > 0
        for metric in ("steps", "qtarget"):
            entity = f"{metric}/{condition(i)}/job_{i}"
            assert counts["/" + entity] == n + 1  # + the static row with its colour and name
            got = scalars(out, entity)
            assert [t for t, _ in got] == ep["episode"].astype(int).tolist()
            np.testing.assert_allclose([v for _, v in got], ep[metric])
        # success rate: the mean of the last 100 episodes' successes, fewer at the start
        s = ep["success"]
        want = [s[max(0, k - SUCCESS_WINDOW + 1): k + 1].mean() for k in range(n)]
        np.testing.assert_allclose([v for _, v in scalars(out, f"success_rate/{condition(i)}/job_{i}")], want)
        ev, _ = _read_csv(sweep / str(i) / "evals.csv")
        keep = np.isfinite(ev["energy_gap"])
        got = scalars(out, f"energy_gap/{condition(i)}/job_{i}")
        assert [t for t, _ in got] == ev["episode"][keep].astype(int).tolist()
        np.testing.assert_allclose([v for _, v in got], ev["energy_gap"][keep])


def test_median_band_across_seeds(sweep, viewed):
    out, _ = viewed
    for cond_jobs in ([i for i in GOOD if JOBS[i][0] == off] for off in ("blocked", "hazard")):
        a, b = (_read_csv(sweep / str(i) / "episodes.csv")[0] for i in cond_jobs)
        common = min(len(a["steps"]), len(b["steps"]))  # episodes numbered 1..n in both
        name = condition(cond_jobs[0])
        med = scalars(out, f"steps/{name}/median")
        assert [t for t, _ in med] == list(range(1, common + 1))
        # two seeds: the median is their mean, the quartiles a quarter of the way from each end
        np.testing.assert_allclose([v for _, v in med], (a["steps"][:common] + b["steps"][:common]) / 2)
        lo, hi = np.minimum(a["steps"][:common], b["steps"][:common]), np.maximum(a["steps"][:common],
                                                                                  b["steps"][:common])
        np.testing.assert_allclose([v for _, v in scalars(out, f"steps/{name}/q25")], lo + 0.25 * (hi - lo))
        np.testing.assert_allclose([v for _, v in scalars(out, f"steps/{name}/q75")], lo + 0.75 * (hi - lo))


def test_final_greedy_paths_of_all_jobs_on_the_level_map(sweep, viewed):
    out, _ = viewed
    counts = row_counts(out)
    images = [k for k in counts if k.startswith("/maps/") and k.endswith("/image")]
    assert len(images) == 1  # one terrain in this sweep
    base = images[0][: -len("/image")]
    summaries = {i: json.loads((sweep / str(i) / "summary.json").read_text()) for i in GOOD}
    (oracle,) = [v for _, v in component_values(out, f"{base}/oracle", "LineStrips2D:strips")]
    assert cells_of(oracle[0]) == [tuple(c) for c in summaries[GOOD[0]]["oracle"]["min_energy_path"]]
    greedy = sorted(k for k in counts if k.startswith(f"{base}/greedy/"))
    assert greedy == sorted(f"{base}/greedy/{condition(i)}/job_{i}" for i in GOOD)
    for i in GOOD:
        (strip,) = [v for _, v in component_values(out, f"{base}/greedy/{condition(i)}/job_{i}",
                                                   "LineStrips2D:strips")]
        assert cells_of(strip[0]) == [tuple(c) for c in summaries[i]["greedy"]["path"]]


def test_bad_input_is_one_line(tmp_path, sweep):
    for args, needle in (([str(tmp_path / "nope")], "no such run or sweep directory"),
                         ([str(sweep), "--out", str(tmp_path / "x.png")], "--out must name a .rrd file"),
                         ([str(sweep), "--out", str(tmp_path / "no" / "x.rrd")], "no such directory")):
        r = run_module("analysis.view", *args)
        assert r.returncode == 2, r.stderr
        assert r.stderr.strip().splitlines()[-1].startswith("error: ") and needle in r.stderr
        assert "Traceback" not in r.stderr
    only_failed = tmp_path / "failed_only"
    only_failed.mkdir()
    for i in set(range(len(JOBS))) - set(GOOD):
        shutil.copytree(sweep / str(i), only_failed / str(i))
    r = run_module("analysis.view", str(only_failed))
    assert r.returncode == 2 and "error: no finished job under" in r.stderr
    assert not (only_failed / "sweep.rrd").exists()


def whole_run_axes(path: Path) -> tuple[int, list]:
    """(time-series views, their TimeAxis view ranges) in the newest blueprint stored in ``path``."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    store = reader.blueprints()[-1]
    views, ranges = 0, []
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if any(n.endswith(":class_identifier") for n in names):
            col = next(n for n in names if n.endswith(":class_identifier"))
            views += sum(v == ["TimeSeries"] or v == "TimeSeries" for v in batch.column(col).to_pylist())
        if "TimeAxis:view_range" in names:
            ranges += batch.column("TimeAxis:view_range").to_pylist()
    return views, ranges


def test_time_series_views_show_the_whole_run(tmp_path, viewed):
    # Without an explicit range the viewer opened plots on a trailing window of ~1000 episodes.
    # An infinite..infinite boundary pair reads back as {start: None, end: None}; an unset axis
    # has no TimeAxis row at all.
    from helpers import compose_cfg

    from hopper_rl.record.rerun_recorder import RerunRecorder
    from hopper_rl.terrain import make_terrain

    rec = RerunRecorder(tmp_path / "run.rrd", "run")
    rec.start(make_terrain(compose_cfg(*TINY).terrain), None)
    rec.log_episodes([{"episode": 1, "frames": 5, "steps": 5, "return": 1.0, "success": 1, "epsilon": 1.0,
                       "loss": None, "qtarget": 0.0}])
    rec.close()
    for path, plots in ((tmp_path / "run.rrd", 8), (viewed[0], 4)):
        views, ranges = whole_run_axes(path)
        assert views == plots, path
        assert ranges == [[{"start": None, "end": None}]] * plots, path


def test_median_band_edge_cases():
    from analysis.view import median_band

    one = (np.array([1, 2, 3]), np.array([1.0, 2.0, 3.0]))
    assert all(len(a) == 0 for a in median_band([one]))  # one seed: no band
    # two seeds with one evaluation each, at different episodes: no episode both have reached
    assert all(len(a) == 0 for a in median_band([(np.array([161]), np.array([0.0])),
                                                  (np.array([159]), np.array([0.0]))]))
    # sparse series are held between their points: at episode 4, seed b's latest value is 20
    grid, med, q25, q75 = median_band([(np.array([1, 4, 6]), np.array([1.0, 4.0, 6.0])),
                                       (np.array([1, 3, 7]), np.array([10.0, 20.0, 30.0]))])
    assert grid.tolist() == [1, 3, 4, 6] and med.tolist() == [5.5, 10.5, 12.0, 13.0]


def test_a_vectorised_sweep_as_one_recording(tmp_path):
    # hydra/launcher=vectorized trains the seeds in one process but writes the same job directories
    d = tmp_path / "vec"
    r = run_module("hopper_rl.run", "-m", *TINY, "agent=dqn", "replay=uniform", "collector.total_frames=600",
                   "seed=0,1", "record.mode=off", "progress=false", "hydra/launcher=vectorized",
                   f"hydra.sweep.dir={d}", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    out = tmp_path / "vec.rrd"
    r = run_module("analysis.view", str(d), "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    assert "2 job(s) in 1 condition(s)" in r.stdout
    counts = row_counts(out)
    jobs = sorted(k for k in counts if k.startswith("/steps/") and "/job_" in k)
    assert len(jobs) == 2 and [k.rsplit("_", 1)[1] for k in jobs] == ["0", "1"]
    for i, entity in enumerate(jobs):
        ep, _ = _read_csv(d / str(i) / "episodes.csv")
        assert len(ep["steps"]) > 0 and [v for _, v in scalars(out, entity[1:])] == ep["steps"].tolist()
