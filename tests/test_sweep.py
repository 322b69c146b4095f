"""Multirun sweeps on real Hydra launchers, end to end: ``python -m hopper_rl.run -m`` with the
joblib launcher and with submitit's local executor, then ``python -m analysis`` on the sweep
directory; the launcher presets in ``conf/hydra/launcher/`` compose."""

from __future__ import annotations

import json
import statistics

import pytest
from conftest import run_module
from helpers import TINY
from hydra import compose, initialize_config_dir

from hopper_rl.config import CONFIG_DIR

# agent=tabular cut down for a test: reaches the tiny map's optimum in a few seconds per job
FAST_TINY = ["agent=tabular", "env.num_envs=64", "eval.every_frames=1024", "agent.batch_size=256", "replay.size=20000",
             "record.mode=off", "progress=false"]


def sweep(tmp_path, launcher: list[str], *params: str):
    d = tmp_path / "sweep"
    r = run_module("hopper_rl.run", "-m", *TINY, *FAST_TINY, *launcher, *params, f"hydra.sweep.dir={d}",
                   timeout=300)
    return d, r


def summaries(d, n: int) -> list[dict]:
    return [json.loads((d / str(i) / "summary.json").read_text()) for i in range(n)]


def check_analysis_matches(d, out, runs: list[dict], failed: list[str] = ()):
    r = run_module("analysis", str(d), "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    data = json.loads((out / "table3.json").read_text())
    assert [p["job"] for p in data["problems"]] == list(failed)
    assert data["expected_jobs"] == len(runs) + len(failed)
    (row,) = data["rows"]
    assert row["seeds"] == [s["seed"] for s in runs]
    episodes = [float(s["converged_episode"]) for s in runs]
    assert row["indicators"]["episode"]["values"] == episodes
    assert row["indicators"]["frames"]["values"] == [float(s["first_success"]["frames"]) for s in runs]
    assert row["indicators"]["episode"]["mean"] == pytest.approx(statistics.fmean(episodes))
    md = (out / "table3.md").read_text()
    assert f"{statistics.fmean(episodes):.0f} ± {statistics.stdev(episodes):.0f} (n={len(runs)})" in md
    assert len(list(out.glob("*.png"))) == 6
    return r


def test_joblib_multirun_and_analysis_with_a_failed_job(tmp_path):
    # 2 starts x 2 seeds in parallel; start [0,2] is walled in (unreachable goal: bad input). The
    # two good jobs must complete, the bad ones record failed.json without ending the sweep, the
    # sweep exits 2 at the end, and the analysis turns the good jobs into the table.
    d, r = sweep(tmp_path, ["hydra/launcher=parallel"], "terrain.start=[0,5],[0,2]", "seed=0,1")
    assert r.returncode == 2, r.stderr[-2000:]
    # Hydra numbers jobs in sweep order: (start [0,5], seed 0), ([0,5], 1), ([0,2], 0), ([0,2], 1)
    for i in (2, 3):
        assert "unreachable" in json.loads((d / str(i) / "failed.json").read_text())["error"]
        assert not (d / str(i) / "summary.json").exists()
    runs = summaries(d, 2)
    assert [s["seed"] for s in runs] == [0, 1] and all(s["optimal"] for s in runs)
    for i in range(2):  # every good job's outputs complete, in its own numbered directory
        for name in ("episodes.csv", "evals.csv", "checkpoint.pt", ".hydra/config.yaml", ".hydra/overrides.yaml"):
            assert (d / str(i) / name).is_file(), (i, name)
    a = check_analysis_matches(d, tmp_path / "out", runs, failed=["2", "3"])
    assert "warning: job 2: failed: goal [0, 0] is unreachable from start [0, 2]" in a.stderr


def test_submitit_local_multirun_and_analysis(tmp_path):
    d, r = sweep(tmp_path, ["hydra/launcher=isolated"], "seed=0,1")
    assert r.returncode == 0, r.stderr[-2000:]
    runs = summaries(d, 2)
    assert all(s["optimal"] for s in runs)
    assert (d / ".submitit").is_dir()  # each job ran as its own submitit process
    check_analysis_matches(d, tmp_path / "out", runs)


def _compose_launcher(name: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=[f"hydra/launcher={name}"], return_hydra_config=True)


@pytest.mark.parametrize("name,target", [
    ("parallel", "JoblibLauncher"), ("isolated", "LocalLauncher"), ("slurm", "SlurmLauncher"),
    pytest.param("ray_local", "RayLauncher", marks=pytest.mark.cluster),
    pytest.param("ray_cluster", "RayLauncher", marks=pytest.mark.cluster),
])
def test_launcher_presets_compose(name, target):
    # The sweep extra is part of `make test`'s install, the ray extra of `make test-cluster`'s (the
    # Ray presets are marked cluster): a missing launcher plugin makes this fail (Hydra cannot
    # compose the preset), it is not skipped.
    cfg = _compose_launcher(name)
    assert cfg.hydra.launcher._target_.endswith(target)
    if name == "slurm":
        assert cfg.hydra.launcher.cpus_per_task == 1 and cfg.hydra.launcher.timeout_min >= 60
    if name == "parallel":
        assert cfg.hydra.launcher.n_jobs == 2
