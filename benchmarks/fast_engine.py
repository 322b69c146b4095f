"""The tabular agent (``agent=tabular``, the fixed-point stop) in the one engine against the
single-seed TorchRL loop it replaced, side by side (a benchmark, not a test).

Each row trains ``agent=tabular`` on one map to its sound stop (``eval.stop_rule=fixed_point``) in a
fresh process: frames and wall seconds to the stop, and whether the greedy path is the oracle's
min-energy optimum. ``--baseline-src DIR`` runs the same settings through the loop
(``hopper_rl.train.loop.train``) of the checkout in DIR (e.g. a ``git worktree`` of commit
7dc2103, the last with the loop), alternating with the engine so both share the machine's minute.

    python benchmarks/fast_engine.py [--terrains B A discrete] [--seeds 0 1] [--baseline-src DIR] [--out FILE]
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import statistics
import subprocess
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]

RUN = """
import json, sys, tempfile, time
from pathlib import Path
import torch
torch.set_num_threads(1)
sys.path.insert(0, "tests")
from helpers import compose_cfg
from hopper_rl.train.inputs import prepare
impl, terrain, seed = sys.argv[1], sys.argv[2], int(sys.argv[3])
agent = "fast" if impl == "loop" else "tabular"  # the loop's checkout (7dc2103) predates the rename
cfg = compose_cfg(f"agent={agent}", f"terrain={terrain}", f"seed={seed}", *sys.argv[4:])
if impl == "loop":
    from hopper_rl.train.loop import train as run
else:
    from hopper_rl.train.engine import train as run
inputs = prepare(cfg)
t0 = time.perf_counter()
s = run(cfg, Path(tempfile.mkdtemp()), "bench", inputs)
wall = time.perf_counter() - t0
print(json.dumps({"frames": s["frames"], "wall": wall, "optimal": s["optimal"], "stopped": s["stopped_early"],
                  "energy_gap": s["gaps"]["energy"]}))
"""


# agent=tabular as it was before its value sweeps and aimed exploration (issue 21's sound stop in fewer frames)
BEFORE = ("agent.explore=uniform", "agent.value_sweeps=0")


def run(src: Path, impl: str, terrain: str, seed: int, *overrides: str) -> dict:
    out = subprocess.run([sys.executable, "-c", RUN, impl, terrain, str(seed), *overrides], cwd=src,
                         capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"})
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--terrains", nargs="+", default=["B", "A", "discrete"])
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    p.add_argument("--baseline-src", type=Path, default=None)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "fast_engine.md")
    args = p.parse_args()
    rows = []
    for terrain in args.terrains:
        for seed in args.seeds:
            row = {"terrain": terrain, "seed": seed}
            if args.baseline_src:
                row["loop"] = run(args.baseline_src, "loop", terrain, seed)
            row["before"] = run(ROOT, "engine", terrain, seed, *BEFORE)
            row["engine"] = run(ROOT, "engine", terrain, seed)
            rows.append(row)
            print(json.dumps(row), flush=True)
    lines = [
        "# The tabular agent to its sound stop: the one engine against the loop it replaced",
        "",
        f"Measured {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC on {platform.machine()}, "
        f"{platform.processor() or 'CPU'}, torch {torch.__version__}, 1 torch thread, each run a fresh process "
        "(the machine shared with other work: wall times are indicative; the ratios are same-minute).",
        "",
        f"`python benchmarks/fast_engine.py --terrains {' '.join(args.terrains)} --seeds "
        f"{' '.join(map(str, args.seeds))}" + (" --baseline-src <worktree of 7dc2103>`" if args.baseline_src else "`"),
        "",
        "`agent=tabular` (256 rovers, exploring starts, Q table, learning reward, duplicate weights, SGD), "
        "`eval.stop_rule=fixed_point` (hopper_rl/train/stopping.py), evaluated every 16 384 frames. Frames and "
        "seconds to the stop. *Uniform*: the engine with `" + " ".join(BEFORE) + "` (agent=tabular before its "
        "value sweeps and aimed exploration); *engine*: agent=tabular as it ships (`agent.value_sweeps=10000`, "
        "`agent.explore=untried`). The loop had neither.",
        "",
        "| terrain | seed | loop frames | loop s | uniform frames | uniform s | engine frames | engine s | "
        "frames loop / engine | time loop / engine | optimal (loop / uniform / engine) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        e, u, b = r["engine"], r["before"], r.get("loop")
        loop_cells = [str(b["frames"]), f"{b['wall']:.1f}"] if b else ["—", "—"]
        ratios = [f"{b['frames'] / e['frames']:.1f}x", f"{b['wall'] / e['wall']:.1f}x"] if b else ["—", "—"]
        optimal = f"{b['optimal'] if b else '—'} / {u['optimal']} / {e['optimal']}"
        lines.append(f"| {r['terrain']} | {r['seed']} | {' | '.join(loop_cells)} | {u['frames']} | {u['wall']:.1f} | "
                     f"{e['frames']} | {e['wall']:.1f} | {' | '.join(ratios)} | {optimal} |")
    if all("loop" in r for r in rows):
        time_ratio = statistics.median(r["loop"]["wall"] / r["engine"]["wall"] for r in rows)
        frame_ratio = statistics.median(r["loop"]["frames"] / r["engine"]["frames"] for r in rows)
        worst = min(r["loop"]["frames"] / r["engine"]["frames"] for r in rows)
        lines += ["", f"Median ratio loop / engine: frames {frame_ratio:.1f}x (smallest {worst:.1f}x), "
                  f"time {time_ratio:.1f}x."]
    args.out.write_text("\n".join(lines) + "\n")
    (args.out.with_suffix(".jsonl")).write_text("".join(json.dumps(r) + "\n" for r in rows))


if __name__ == "__main__":
    main()
