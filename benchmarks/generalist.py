"""Issue 12's measurements: the pre-trained planner zero-shot on unseen maps, against the oracle.

    python benchmarks/generalist.py                                    # checkpoints/pretrained.pt
    python benchmarks/generalist.py --alternative /tmp/conv/checkpoint.pt --out benchmarks/results

Tables (every map scored by the exact oracle; the network acts from the ``map`` observation):

1. zero-shot on the checkpoint's held-out test sets (seeded test split, disjoint from training):
   mixed sizes 16-40, 30 x 30, 40 x 40 (the largest training size; none of these maps was seen);
2. the paper's maps (discrete, A, B, B + 1-4 % with seed 2020) with their own start and target,
   and with ``--pairs`` random reachable start/target pairs each;
3. the alternative architecture (``--alternative``, a ``planner.arch=conv`` checkpoint) on the
   same test maps;
4. closed loop at 4 % map error: believed B (and believed 30 x 30 test maps), true ground perturbed
   4 % (``--episodes`` seeds), sensing radius ``--radius``: (a) the oracle's plan open loop, (b)
   oracle replanning on contradiction, (c) the planner fed its sensed map;
5. the training curve stored in the checkpoint (test success and energy gap against maps seen).

Writes ``generalist.md`` and ``generalist.json`` into ``--out``. Not a test: numbers are measured.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hopper_rl.agents.planner import load_planner  # noqa: E402
from hopper_rl.closed_loop import compare, network_policy  # noqa: E402
from hopper_rl.closed_loop import summarize as summarize_loop  # noqa: E402
from hopper_rl.env.rules import Rewards  # noqa: E402
from hopper_rl.oracle.replan import goal_reachable  # noqa: E402
from hopper_rl.terrain import Terrain, discrete, perturb, surface_a, surface_b  # noqa: E402
from hopper_rl.train.planner_eval import score, summarize  # noqa: E402

PAPER = {
    "discrete": discrete, "A": surface_a, "B": surface_b,
    **{f"B+{p}%": (lambda p=p: perturb(surface_b(), p, 2020)) for p in (1, 2, 3, 4)},
}


def test_maps(ckpt: dict) -> dict[str, list[Terrain]]:
    from omegaconf import OmegaConf

    from hopper_rl.pretrain import make_distribution, test_sets

    cfg = OmegaConf.create(ckpt["config"])
    return test_sets(make_distribution(cfg), cfg, goal_reachable)


def paper_maps(pairs: int, seed: int = 12) -> dict[str, list[Terrain]]:
    out = {}
    rng = np.random.default_rng(seed)
    for name, make in PAPER.items():
        t = make()
        maps = [t]
        while len(maps) < 1 + pairs:
            s, g = (int(v) for v in rng.integers(0, t.levels.size, size=2))
            c = Terrain(t.levels, t.cell(s), t.cell(g), name=f"{name}:random")
            if s != g and abs(c.start[0] - c.goal[0]) + abs(c.start[1] - c.goal[1]) >= 8 and goal_reachable(c):
                maps.append(c)
        out[name] = maps
    return out


def table(rows: dict[str, dict]) -> str:
    lines = ["| maps | n | reach the target | exact min energy | exact energy and fewest steps | mean energy excess |",
             "|---|---|---|---|---|---|"]
    for name, s in rows.items():
        ex = "—" if s["mean_excess"] is None else f"{100 * s['mean_excess']:.2f} %"
        lines.append(f"| {name} | {s['maps']} | {100 * s['reached']:.1f} % | {100 * s['exact']:.1f} % | "
                     f"{100 * s['exact_and_fewest_steps']:.1f} % | {ex} |")
    return "\n".join(lines)


def loop_table(rows: dict[str, dict]) -> str:
    lines = ["| believed map -> truth | episodes | controller | success | mean excess over the true optimum "
             "(reached) | ... on episodes all three reached | mean replans |", "|---|---|---|---|---|---|---|"]
    names = {"open_loop": "(a) oracle plan, open loop", "replan": "(b) oracle, replans on contradiction",
             "policy": "(c) pre-trained planner, sensed map"}
    for name, s in rows.items():
        for c, label in names.items():
            r = s[c]
            me = "—" if r["mean_excess"] is None else f"{r['mean_excess']:.4f}"
            mc = "—" if r["mean_excess_common"] is None else f"{r['mean_excess_common']:.4f}"
            lines.append(f"| {name} | {s['episodes']} | {label} | {100 * r['success']:.1f} % | {me} | {mc} | "
                         f"{r['mean_replans']:.1f} |")
    return "\n".join(lines)


def warm_start_runs(frames: int, seed: int) -> dict:
    """agent=tabular on B from scratch and from ``+agent.init=pretrained``: frames until the greedy
    path's energy is the oracle's (evals.csv), and the run's own wall seconds."""
    import csv
    import tempfile

    out = {}
    for name, extra in (("scratch", []), ("warm", ["+agent.init=pretrained"])):
        with tempfile.TemporaryDirectory() as d:
            cmd = [sys.executable, "-m", "hopper_rl.run", "agent=tabular", "terrain=B", f"seed={seed}",
                   f"collector.total_frames={frames}", "eval.every_frames=4096", "eval.stop_when_stable=0",
                   "record.mode=off", "progress=false", f"hydra.run.dir={d}", *extra]
            res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
            if res.returncode != 0:
                raise SystemExit(f"error: {' '.join(cmd)} failed: {res.stderr.strip().splitlines()[-1]}")
            rows = list(csv.DictReader(open(Path(d) / "evals.csv")))
            first = next((int(r["frames"]) for r in rows if r["energy_gap"] not in ("", "inf")
                          and abs(float(r["energy_gap"])) < 1e-9), None)
            summary = json.loads((Path(d) / "summary.json").read_text())
            out[name] = {"first_optimal_frames": first, "evaluations": len(rows),
                         "gap_at_first_eval": rows[0]["energy_gap"] if rows else None,
                         "wall_seconds": summary.get("wall_seconds")}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default=str(ROOT / "checkpoints" / "pretrained.pt"))
    ap.add_argument("--alternative", default=None, help="a planner.arch=conv checkpoint to compare")
    ap.add_argument("--pairs", type=int, default=30, help="random start/target pairs per paper map")
    ap.add_argument("--episodes", type=int, default=50, help="closed-loop truth seeds per believed map")
    ap.add_argument("--radius", type=float, default=2.0)
    ap.add_argument("--large", type=int, default=50, help="test maps larger than any training map (0: skip)")
    ap.add_argument("--large-side", type=int, default=64)
    ap.add_argument("--warm-frames", type=int, default=65536, help="agent=tabular frames per warm-start run (0: skip)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    load_before = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    t0 = time.perf_counter()
    planner, ckpt = load_planner(args.checkpoint)
    rewards = Rewards()
    result: dict = {"checkpoint": args.checkpoint, "train": ckpt.get("summary"), "history": ckpt.get("history")}
    sets = test_maps(ckpt)
    if args.large:  # larger than any training map (training sides are 16-40), same test split
        from omegaconf import OmegaConf

        from hopper_rl.pretrain import make_distribution

        dist = make_distribution(OmegaConf.create(ckpt["config"]))
        sets[f"square{args.large_side} (larger than training)"] = dist.split(
            "test", args.large, goal_reachable, start=900_000, height=args.large_side, width=args.large_side)
    result["zero_shot"] = {k: summarize(score(planner, t, rewards) for t in maps) for k, maps in sets.items()}
    paper = paper_maps(args.pairs)
    result["paper_own_cells"] = {k: summarize([score(planner, maps[0], rewards)]) for k, maps in paper.items()}
    result["paper_random_pairs"] = {k: summarize(score(planner, t, rewards) for t in maps) for k, maps in paper.items()}
    if args.alternative:
        alt, alt_ckpt = load_planner(args.alternative)
        result["alternative"] = {"checkpoint": args.alternative, "train": alt_ckpt.get("summary"),
                                 "planner": alt_ckpt["config"]["planner"], "train_cfg": alt_ckpt["config"]["train"],
                                 "zero_shot": {k: summarize(score(alt, t, rewards) for t in maps)
                                               for k, maps in sets.items()}}
    policy = network_policy(planner, rewards, "blocked")
    loops = {}
    b = surface_b()
    rows = [compare(b.levels, perturb(b, 4, s), args.radius, rewards, "blocked", policy) for s in range(args.episodes)]
    loops["B -> B+4% (seeds 0..)"] = summarize_loop(rows)
    rows = [compare(t.levels, perturb(t, 4, i), args.radius, rewards, "blocked", policy)
            for i, t in enumerate(sets["square30"][: args.episodes])]
    loops["30x30 test map -> it +4%"] = summarize_loop(rows)
    result["closed_loop"] = loops
    if args.warm_frames:
        result["warm_start"] = warm_start_runs(args.warm_frames, 0)
    result["seconds"] = round(time.perf_counter() - t0, 1)
    load_after = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "generalist.json").write_text(json.dumps(result, indent=1) + "\n")
    train = result["train"] or {}
    lines = [
        "# Pre-trained planner (issue 12): zero-shot on unseen maps, and closed loop on a wrong map",
        "",
        f"Measured {datetime.now(UTC):%Y-%m-%d %H:%M} UTC on {platform.machine()} "
        f"({len(__import__('os').sched_getaffinity(0))} cores, shared with other engineers), one torch thread. "
        f"Load before: `{load_before}`; after: `{load_after}`. Benchmark wall time {result['seconds']} s.",
        f"Command: `python benchmarks/generalist.py {' '.join(sys.argv[1:])}`. Raw numbers: `generalist.json`.",
        "",
        f"Checkpoint `{Path(args.checkpoint).name}`: {train.get('arch')} planner, {train.get('parameters')} "
        f"parameters, {train.get('steps')} training steps on {train.get('maps_seen')} oracle-labelled training "
        f"maps in {train.get('train_seconds')} s of wall time (test-set generation and the final test included).",
        "Energy excess: (energy − oracle's minimum) / minimum on the maps whose minimum is above 0, over the maps "
        "where the target was reached. Exact: energy equal to the oracle's (1e-9).",
        "",
        "## Zero-shot on held-out test maps (seeded test split, disjoint from training)",
        "",
        table(result["zero_shot"]),
        "",
        "## The paper's maps",
        "",
        "Own start and target (one map each):",
        "",
        table(result["paper_own_cells"]),
        "",
        f"The same maps with {args.pairs} random reachable start/target pairs each (plus their own):",
        "",
        table(result["paper_random_pairs"]),
        "",
    ]
    if args.alternative:
        a = result["alternative"]
        at = a["train"] or {}
        lines += [
            "## Alternative architecture: fully convolutional Q map (no value iteration)",
            "",
            f"`{a['checkpoint']}`: {at.get('arch')}, {at.get('parameters')} parameters, {at.get('steps')} steps on "
            f"{at.get('maps_seen')} maps in {at.get('train_seconds')} s (wall-clock cap), same test maps. Made by "
            f"`python -m hopper_rl.pretrain planner.arch=conv planner.hidden={a['planner'].get('hidden')} "
            f"train.steps={a['train_cfg'].get('steps')} train.lr={a['train_cfg'].get('lr')} "
            f"train.max_seconds={a['train_cfg'].get('max_seconds')} train.eval_every=100` (not committed):",
            "",
            table(a["zero_shot"]),
            "",
        ]
    lines += [
        f"## Closed loop at 4 % map error (sensing radius {args.radius:g})",
        "",
        "Excess in energy units (the true optimum is the oracle on the true map from the start).",
        "",
        loop_table(loops),
        "",
    ]
    if "warm_start" in result:
        w = result["warm_start"]
        lines += [
            f"## Warm start: agent=tabular on B, {args.warm_frames} frames, seed 0 "
            "(greedy evaluation every 4096 frames)",
            "",
            "| start | frames to the first min-energy greedy path | energy gap at the first evaluation | "
            "run wall seconds |",
            "|---|---|---|---|",
            *[f"| {k} | {v['first_optimal_frames']} | {v['gap_at_first_eval']} | {v['wall_seconds']} |"
              for k, v in w.items()],
            "",
        ]
    lines += [
        "## Training curve (the checkpoint's own, on the first mixed test maps)",
        "",
        "| step | training maps seen | seconds | loss | reach | exact | mean excess |",
        "|---|---|---|---|---|---|---|",
    ]
    for h in result["history"] or []:
        ex = "—" if h["mean_excess"] is None else f"{100 * h['mean_excess']:.2f} %"
        lines.append(f"| {h['step']} | {h['maps_seen']} | {h['seconds']} | {h['loss']:.4g} | "
                     f"{100 * h['reached']:.0f} % | {100 * h['exact']:.0f} % | {ex} |")
    (out / "generalist.md").write_text("\n".join(lines) + "\n")
    print(json.dumps({k: result[k] for k in ("zero_shot", "closed_loop")}, indent=1))


if __name__ == "__main__":
    main()
