"""Sweeps on real cluster engines: Ray (a local runtime, and a head node started for the test) and
Slurm (a single-node cluster on loopback, ``scripts/slurm_local.sh``).

Every check is marked ``cluster`` and runs in ``make test-cluster``, which installs the ``ray`` and
``sweep`` extras (the default suite installs no Ray): the local-Ray sweep (about 20 s), and the
head-node and Slurm checks, which start daemons and take a minute or more.
Every check ends by looking for Ray/Slurm processes it started and left behind.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import ROOT, run_module
from helpers import TINY

from hopper_rl.record.readback import row_counts

# agent=tabular cut down for a test: reaches the tiny map's optimum in a few seconds per job
FAST_TINY = ["agent=tabular", "env.num_envs=64", "eval.every_frames=1024", "agent.batch_size=256", "replay.size=20000",
             "progress=false"]
RAY_NAMES = ("raylet", "gcs_server", "ray::", "ray/dashboard", "ray/_private", "ray.util.client")


def _processes(names: tuple[str, ...]) -> dict[int, str]:
    """PID -> command line of this machine's processes whose command line contains one of ``names``."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:
            continue
        if any(n in cmd for n in names):
            out[int(d.name)] = cmd
    return out


def _check_job(job: Path, seed: int) -> None:
    s = json.loads((job / "summary.json").read_text())
    assert s["seed"] == seed and s["optimal"], s
    for name in ("episodes.csv", "evals.csv", "checkpoint.pt", ".hydra/config.yaml", "recording.rrd"):
        assert (job / name).is_file(), (job, name)
    # the recording is complete and holds one metrics row per logged episode
    episodes = sum(1 for _ in (job / "episodes.csv").open()) - 1
    assert episodes == s["episodes"] > 0
    assert row_counts(job / "recording.rrd")["/metrics/steps"] == episodes


@pytest.mark.cluster
def test_ray_local_two_job_sweep(tmp_path):
    before = set(_processes(RAY_NAMES))
    d = tmp_path / "sweep"
    r = run_module("hopper_rl.run", "-m", *TINY, *FAST_TINY, "hydra/launcher=ray_local", "seed=0,1",
                   f"hydra.sweep.dir={d}", timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Ray Launcher is launching 2 jobs" in r.stdout + r.stderr
    assert "Started a local Ray instance" in r.stdout + r.stderr
    for i in (0, 1):
        _check_job(d / str(i), seed=i)
    left = {p: c for p, c in _processes(RAY_NAMES).items() if p not in before}
    assert not left, f"Ray processes left behind: {left}"


@pytest.mark.cluster
def test_ray_launcher_is_installed():
    # The ray extra is part of `make test-cluster`'s install: a missing plugin is an error, not a skip.
    import hydra_plugins.hydra_ray_launcher  # noqa: F401
    import ray

    assert ray.__version__ == "2.60.0"


@pytest.mark.cluster
def test_ray_cluster_sweep_onto_a_head_node(tmp_path):
    before = set(_processes(RAY_NAMES))
    d = tmp_path / "sweep"
    env = {**os.environ, "SWEEP_DIR": str(d), "RAY_PORT": "6391"}
    r = subprocess.run([str(ROOT / "scripts" / "ray_head_local.sh"), *TINY, *FAST_TINY, "seed=0,1"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    out = r.stdout + r.stderr
    assert r.returncode == 0, r.stdout[-3000:] + "\n--- stderr ---\n" + r.stderr[-1500:]
    # the sweep joined the running head (Ray names it by the machine's address, not 127.0.0.1)
    assert "Initializing ray with config: {'address': '127.0.0.1:6391'" in out
    assert "Connecting to existing Ray cluster at address:" in out and "Started a local Ray instance" not in out
    assert "no process of this ray head is left" in out
    for i in (0, 1):
        _check_job(d / str(i), seed=i)
    left = {p: c for p, c in _processes(RAY_NAMES).items() if p not in before}
    assert not left, f"Ray processes left behind: {left}"


SLURM_NAMES = ("slurmctld", "slurmd", "munged", "slurmstepd")


@pytest.mark.cluster
def test_slurm_sweep_with_a_failed_and_a_preempted_job(tmp_path):
    if shutil.which("slurmctld") is None or shutil.which("munged") is None:
        pytest.fail("the Slurm check needs Debian's slurm-wlm and munge: apt-get install -y slurm-wlm munge")
    before = set(_processes(SLURM_NAMES))
    work = tmp_path / "slurm"
    r = subprocess.run([str(ROOT / "scripts" / "slurm_local.sh"), str(work)], cwd=ROOT,
                       capture_output=True, text=True, timeout=900)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-4000:]
    sweep = work / "sweep"
    # job 0: bad map -> failed.json, no summary; job 1 and 2 complete; job 3 pre-empted then resumed
    failed = json.loads((sweep / "0" / "failed.json").read_text())
    assert "ragged map" in failed["error"]
    assert not (sweep / "0" / "summary.json").exists()
    for i in (1, 2, 3):
        s = json.loads((sweep / str(i) / "summary.json").read_text())
        assert s["optimal"], (i, s)
    assert json.loads((sweep / "3" / "summary.json").read_text())["resumes"] == 1
    assert (sweep / "3" / "recording.resume1.rrd").is_file()
    assert "preempted: job 3 stopped by SIGTERM with a checkpoint" in out
    left = {p: c for p, c in _processes(SLURM_NAMES).items() if p not in before}
    assert not left, f"Slurm processes left behind: {left}"
