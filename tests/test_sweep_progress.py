"""One progress bar across a sweep's jobs (basic and joblib launchers), and the sweep's end screen."""

from __future__ import annotations

import json

from conftest import run_module
from helpers import TINY
from tqdm import tqdm

from hopper_rl.sweep_progress import job_frames, last_frames, sweep_frames

FAST_TINY = ["agent=tabular", "env.num_envs=64", "eval.every_frames=1024", "agent.batch_size=256", "replay.size=20000",
             "record.mode=off", "collector.total_frames=20000"]


def test_last_frames_reads_the_last_complete_row(tmp_path):
    p = tmp_path / "episodes.csv"
    assert last_frames(p) == 0  # not there yet
    p.write_text("episode,frames,seconds\n")
    assert last_frames(p) == 0
    rows = "".join(f"{i},{64 * i},0.1\n" for i in range(1, 3000))  # longer than the 4 kB tail it reads
    p.write_text("episode,frames,seconds\n" + rows + "3000,19")  # the last row half-written
    assert last_frames(p) == 64 * 2999


def test_job_frames_of_finished_failed_and_running_jobs(tmp_path):
    done, failed, running, waiting = (tmp_path / n for n in ("done", "failed", "running", "waiting"))
    for d in (done, failed, running):
        d.mkdir()
    (done / "summary.json").write_text(json.dumps({"frames": 4096}))
    (failed / "failed.json").write_text(json.dumps({"error": "bad map"}))
    (running / "episodes.csv").write_text("episode,frames\n1,640\n2,1280\n")
    assert job_frames(done, 10_000) == (4096, 4096)  # stopped early: its own frames are its total
    assert job_frames(failed, 10_000) == (0, 0)
    assert job_frames(running, 10_000) == (1280, 10_000)
    for i, d in enumerate((done, failed, running)):
        d.rename(tmp_path / str(i))
    # job 3 has no directory yet: the sweep's default budget
    assert sweep_frames(tmp_path, 4, 10_000) == (4096 + 1280, 4096 + 10_000 + 10_000, 2)


def test_one_bar_for_a_joblib_sweep_and_its_end_screen(tmp_path):
    d = tmp_path / "sweep"
    r = run_module("hopper_rl.run", "-m", *TINY, *FAST_TINY, "hydra/launcher=parallel", "seed=0,1",
                   "progress=true", f"hydra.sweep.dir={d}", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    summaries = [json.loads((d / str(i) / "summary.json").read_text()) for i in (0, 1)]
    bars = [line for line in r.stderr.replace("\r", "\n").splitlines() if "frame/s" in line or "it/s" in line]
    assert bars, r.stderr[-2000:]
    # one bar, the sweep's: no job drew its own
    assert all(line.startswith("sweep of 2 jobs") for line in bars), bars
    total = tqdm.format_sizeof(sum(s["frames"] for s in summaries))  # as the bar prints it (unit_scale)
    assert "2/2 jobs done" in bars[-1] and "100%" in bars[-1] and f"{total}/{total}" in bars[-1]
    # the end screen: every job against the oracle, and where to look
    screen = r.stderr[r.stderr.index("hopper_rl sweep: 2 job(s)"):]
    assert "optimum   : detour6: min energy 0.0 in 13 steps" in screen
    for i, s in enumerate(summaries):
        assert s["optimal"]
        assert f"     {i}     {s['seed']}  {s['frames']:>8}" in screen
    assert "2 of 2 finished job(s) have a greedy path to the goal, 2 of them min-energy optimal" in screen
    # record.mode=off (FAST_TINY): no recordings to point at
    assert "recordings: none in the job directories" in screen and "analysis.view" not in screen
