"""Run the positive-control grid: the paper's agent on terrain B from starts d steps before the goal.

    python experiments/positive_control/run.py [--seeds 6] [--frames 60000] [--gammas 0.9,0.99,0.95] \
        [--out multirun/positive_control] [--dry-run]

One vectorised sweep per gamma (``hydra/launcher=vectorized``): its jobs differ only in seed and
``terrain.start``, so each gamma's seeds x starts are trained as one group, one gamma after
another, at the lowest CPU priority (``nice -n 19``). The start cells come from the oracle
(:func:`starts.start_cell`). Each sweep's command and wall time are appended to
``OUT/commands.json``, which ``build.py`` reads.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from provenance import git_commit  # noqa: E402
from starts import DISTANCES, compose_exp, start_cell  # noqa: E402


def sweep_args(gamma: float, cells: list[tuple[int, int]], seeds: int, frames: int, sweep_dir: str,
               first_seed: int = 0) -> list[str]:
    starts = ",".join(f"[{x},{y}]" for x, y in cells)
    seed = f"range({seeds})" if first_seed == 0 else f"range({first_seed},{first_seed + seeds})"
    return ["-m", "+exp=terrainB", f"seed={seed}", f"agent.gamma={gamma}", f"terrain.start={starts}",
            f"collector.total_frames={frames}", "record.mode=off", "progress=false",
            "hydra/launcher=vectorized", f"hydra.sweep.dir={sweep_dir}"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=6)
    p.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed+seeds-1")
    p.add_argument("--frames", type=int, default=60_000)
    p.add_argument("--gammas", default="0.9,0.99,0.95")
    p.add_argument("--distances", default=",".join(map(str, DISTANCES)))
    p.add_argument("--out", default="multirun/positive_control")
    p.add_argument("--dry-run", action="store_true")
    a = p.parse_args(argv)
    argv_shown = sys.argv[1:] if argv is None else argv
    cfg = compose_exp()
    cells = [start_cell(int(d), cfg) for d in a.distances.split(",")]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "commands.json"
    done = json.loads(log.read_text()) if log.exists() else []
    for gamma in (float(g) for g in a.gammas.split(",")):
        sweep_dir = f"{a.out}/g{gamma}" + (f"_s{a.first_seed}" if a.first_seed else "")
        cmd = ["nice", "-n", "19", sys.executable, "-m", "hopper_rl.run",
               *sweep_args(gamma, cells, a.seeds, a.frames, sweep_dir, a.first_seed)]
        shown = "nice -n 19 python -m hopper_rl.run " + " ".join(shlex.quote(c) for c in cmd[6:])
        print(shown, flush=True)
        if a.dry_run:
            continue
        commit = git_commit()  # the code as the sweep starts: it is what trains
        t0 = time.time()
        rc = subprocess.call(cmd, env=os.environ.copy())
        wall = round(time.time() - t0, 1)
        print(f"  rc {rc}, {wall} s wall", flush=True)
        done.append({"driver": "python experiments/positive_control/run.py " + " ".join(map(shlex.quote, argv_shown)),
                     "gamma": gamma, "sweep_dir": sweep_dir, "command": shown, "rc": rc, "wall_seconds": wall,
                     "commit": commit,
                     "finished_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())})
        log.write_text(json.dumps(done, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
