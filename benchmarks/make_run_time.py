"""Wall time of ``make run`` (the design card's job) and the vectorised agents' speed inside it.

    python benchmarks/make_run_time.py [--frames 15000] [--seeds 8] [--out benchmarks/results/make_run.md]

Runs ``make run RUN_FRAMES=... RUN_SEEDS=...`` as a user would (the venv already built), times it,
and reads each job's ``summary.json`` for its frames per second. Appends one row per call to the
Markdown file, with the date and the machine's load (``uptime``) before and after: the machine
this project runs on is shared, and the time depends on what else runs.
"""

from __future__ import annotations

import argparse
import datetime
import json
import re
import statistics
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HEADER = """# `make run`: wall time

The design card's job, `make run` (`python -m hopper_rl.run -m +exp=perturb4pct
hydra/launcher=vectorized seed=range(SEEDS) collector.total_frames=FRAMES`, then `python -m
analysis.view` on the sweep), after set-up (the venv built). Measured with
`python benchmarks/make_run_time.py --frames FRAMES --seeds SEEDS`; 2-core machine shared with
other engineers' jobs (load average from `uptime`, before → after). Target: ≤ 3 minutes.

| date (UTC) | seeds | frames each | wall (s) | frames/s per agent (median) | reach goal | load before → after |
|---|---|---|---|---|---|---|
"""


def load() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.split("load average:")[-1].strip()


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=15000)
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "make_run.md")
    a = p.parse_args()
    before = load()
    t0 = time.perf_counter()
    r = subprocess.run(["make", "run", f"RUN_FRAMES={a.frames}", f"RUN_SEEDS={a.seeds}"], cwd=ROOT,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = load()
    if r.returncode != 0:
        raise SystemExit(f"error: make run failed ({r.returncode}): {r.stderr[-500:]}")
    sweep = ROOT / re.search(r"wrote (\S+)/sweep\.rrd", r.stdout + r.stderr).group(1)
    summaries = [json.loads(f.read_text()) for f in sorted(sweep.glob("*/summary.json"))]
    fps = statistics.median(s["frames_per_second"] for s in summaries)
    reached = sum(s["greedy"]["reached"] for s in summaries)
    row = (f"| {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} | {a.seeds} | {a.frames} | {wall:.0f} | {fps:.0f} "
           f"| {reached} of {len(summaries)} | {before} → {after} |\n")
    if not a.out.exists():
        a.out.write_text(HEADER)
    with a.out.open("a") as f:
        f.write(row)
    print(row, end="")


if __name__ == "__main__":
    main()
