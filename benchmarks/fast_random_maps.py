"""agent=tabular on random maps from the stress generator: is its final path min-energy optimal? (not a test)

Maps come from ``tests/test_stress.py::random_terrain`` (2-40 cells a side, non-square, independent
cliffs, smooth hills, walls with gaps, terraces; random start and goal), seeds 0, 1, 2, ...; maps
whose goal the oracle cannot reach are skipped (and counted) until ``--maps`` reachable ones ran.
Each map trains ``agent=tabular`` in-process with the paper's rewards and ``off_map=blocked``, then
compares the final greedy path with the oracle: optimal = same energy (1e-9); also steps ratio,
whether its own stopping rule ended the run, frames and wall seconds.

    python -m benchmarks.fast_random_maps --maps 200 [--rule fixed_point|stable]
        [--out benchmarks/results/fast_random_maps]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def run_map(seed: int, rule: str, workdir: Path) -> dict | None:
    import torch
    from hydra import compose, initialize_config_dir

    from hopper_rl.config import CONFIG_DIR
    from hopper_rl.env.rules import Rewards
    from hopper_rl.oracle import solve
    from hopper_rl.train.engine import train
    from tests.test_stress import random_terrain

    terrain = random_terrain(np.random.default_rng(seed))
    plan = solve(terrain, Rewards(), 1.0, "blocked")
    if not plan.reachable:
        return None
    path = workdir / f"map{seed}.csv"
    np.savetxt(path, terrain.levels - terrain.levels.min(), fmt="%d", delimiter=",")
    overrides = ["agent=tabular", "terrain=file", f"terrain.path={path}",
                 f"terrain.start=[{terrain.start[0]},{terrain.start[1]}]",
                 f"terrain.goal=[{terrain.goal[0]},{terrain.goal[1]}]",
                 f"seed={seed}", "progress=false", "record.mode=off", f"++eval.stop_rule={rule}"]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    summary = train(cfg, workdir / f"run{seed}", run_name=f"map{seed}")
    wall = time.perf_counter() - t0
    return {"seed": seed, "shape": list(terrain.levels.shape), "kind": terrain.name,
            "oracle_energy": plan.min_energy.energy, "oracle_steps": plan.min_energy.steps,
            "energy": summary["greedy"]["energy"], "steps": summary["greedy"]["steps"],
            "reached": summary["greedy"]["reached"], "optimal": summary["optimal"],
            "steps_ratio": summary["steps_ratio"], "stopped_early": summary["stopped_early"],
            "frames": summary["frames"], "seconds": round(wall, 2)}


def table(rows: list[dict], skipped: int, rule: str, load: str) -> str:
    optimal = sum(r["optimal"] for r in rows)
    stopped = [r for r in rows if r["stopped_early"]]
    secs, frames = [r["seconds"] for r in rows], [r["frames"] for r in rows]

    def p90(values: list) -> float:
        return sorted(values)[int(0.9 * (len(values) - 1))]

    lines = [f"# agent=tabular on {len(rows)} random maps (stop rule `{rule}`)", "",
             f"Command: `python -m benchmarks.fast_random_maps --maps {len(rows)} --rule {rule}`; "
             f"{skipped} generated maps skipped as unreachable. Load while running: {load}.", "",
             "| maps | min-energy optimal | stopped by its rule | median frames | p90 frames | max frames | median s | "
             "p90 s | max s | steps ratio > 1 |",
             "|---|---|---|---|---|---|---|---|---|---|",
             f"| {len(rows)} | {optimal} ({100 * optimal / max(1, len(rows)):.1f} %) | {len(stopped)} | "
             f"{statistics.median(frames):,.0f} | {p90(frames):,} | {max(frames):,} | "
             f"{statistics.median(secs):.1f} | {p90(secs):.1f} | {max(secs):.1f} | "
             f"{sum(1 for r in rows if r['steps_ratio'] and r['steps_ratio'] > 1)} |", "",
             "Not optimal:", ""]
    bad = [r for r in rows if not r["optimal"]]
    lines += [f"- map {r['seed']} {r['kind']} {r['shape']}: energy {r['energy']} vs {r['oracle_energy']}, "
              f"steps {r['steps']} vs {r['oracle_steps']}, stopped {r['stopped_early']}, frames {r['frames']}"
              for r in bad] or ["- none"]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--maps", type=int, default=200)
    ap.add_argument("--first", type=int, default=0, help="first generator seed")
    ap.add_argument("--rule", default="fixed_point", choices=["fixed_point", "stable"])
    ap.add_argument("--out", default="benchmarks/results/fast_random_maps")
    args = ap.parse_args()
    out = Path(args.out + f"_{args.rule}")
    rows, skipped, seed = [], 0, args.first
    with tempfile.TemporaryDirectory() as tmp:
        while len(rows) < args.maps:
            row = run_map(seed, args.rule, Path(tmp))
            seed += 1
            if row is None:
                skipped += 1
                continue
            rows.append(row)
            print(json.dumps(row), flush=True)
            with out.with_suffix(".jsonl").open("a" if len(rows) > 1 else "w") as f:
                f.write(json.dumps(row) + "\n")
            load = "load average " + ", ".join(f"{v:.2f}" for v in os.getloadavg())
            out.with_suffix(".md").write_text(table(rows, skipped, args.rule, load))  # so far, if stopped early
    print(table(rows, skipped, args.rule, load))


if __name__ == "__main__":
    main()
