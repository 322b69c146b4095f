"""Wall seconds and frames until the greedy path is min-energy optimal (not a test).

For each scenario (discrete, A, B, B + 1..4 %) and seed, under a wall-time cap:
- ``fast``: ``python -m hopper_rl.run agent=tabular`` (stops by its own rule);
- ``paper``: ``python -m hopper_rl.run`` with the paper's agent (Double + Dueling + PER, Table 2);
- ``sb3``: Stable-Baselines3 DQN with the paper's settings on a Gymnasium wrapper of the same MDP
  (``benchmarks/peers``).
"Optimal" means what the issue asks: energy equal to the oracle's and steps at most 1.05 x its
steps, read off the periodic greedy evaluations (``evals.csv``; SB3: its callback). The oracle only
scores; no learner sees it. Seconds count from the start of training (imports and set-up excluded).

    python benchmarks/agents_vs_peers.py [--agents fast paper sb3] [--scenarios ...] [--seeds 0 1 2 3 4]
        [--cap 60] [--out benchmarks/results/agents_vs_peers]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SCENARIOS: dict[str, tuple[str, float]] = {
    "discrete": ("discrete", 0), "A": ("A", 0), "B": ("B", 0),
    "B+1%": ("B", 1), "B+2%": ("B", 2), "B+3%": ("B", 3), "B+4%": ("B", 4),
}
AGENT_OVERRIDES = {"fast": ["agent=tabular"], "paper": ["agent=double_dueling", "replay=prioritized"]}
STEPS_TOLERANCE = 1.05


def first_optimal(evals: Path, energy: float, steps: int) -> tuple[float, int] | None:
    """(seconds, frames) of the first evaluation meeting the target, from a run's evals.csv."""
    if not evals.is_file():
        return None
    with evals.open() as f:
        for row in csv.DictReader(f):
            if row["reached"] == "1" and row["energy"] and math.isclose(float(row["energy"]), energy, abs_tol=1e-9) \
                    and int(row["steps"]) <= STEPS_TOLERANCE * steps:
                return float(row["seconds"]), int(row["frames"])
    return None


def run_ours(agent: str, scenario: str, seed: int, cap: float) -> dict:
    terrain, percent = SCENARIOS[scenario]
    from benchmarks.peers.sb3_dqn import load_terrain
    from hopper_rl.oracle import solve

    plan = solve(load_terrain(terrain, percent))
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "hopper_rl.run", *AGENT_OVERRIDES[agent], f"terrain={terrain}",
               f"terrain.perturb.percent={percent}", f"seed={seed}", "record.mode=off", "progress=false",
               *(["collector.total_frames=100000000"] if agent == "paper" else []),
               f"hydra.run.dir={tmp}"]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        t0 = time.perf_counter()
        capped = False
        try:
            _, err = proc.communicate(timeout=cap + 30)  # + start-up (imports) before training starts
        except subprocess.TimeoutExpired:
            capped = True
            proc.send_signal(signal.SIGTERM)  # the run exits cleanly: its evals.csv is complete
            _, err = proc.communicate()
        wall = time.perf_counter() - t0
        hit = first_optimal(Path(tmp) / "evals.csv", plan.min_energy.energy, plan.min_energy.steps)
        summary_path = Path(tmp) / "summary.json"
        summary = json.loads(summary_path.read_text()) if summary_path.is_file() else None
        last_frames = None
        if (Path(tmp) / "evals.csv").is_file():
            rows = list(csv.DictReader((Path(tmp) / "evals.csv").open()))
            last_frames = int(rows[-1]["frames"]) if rows else None
    if hit is not None and hit[0] > cap:
        hit = None  # found after the cap: does not count
    return {
        "agent": agent, "scenario": scenario, "seed": seed, "reached_optimal": hit is not None,
        "seconds": None if hit is None else hit[0], "frames": None if hit is None else hit[1],
        "capped": capped, "process_wall": round(wall, 1), "returncode": proc.returncode,
        "stopped_by_itself_s": None if summary is None else summary["wall_seconds"],
        # the run's own verdict where it ended (by its stopping rule or the cap), oracle-scored
        "final_optimal": bool(summary and summary["optimal"] and summary["steps_ratio"] <= STEPS_TOLERANCE),
        "frames_total": summary["frames"] if summary else last_frames,
        "oracle_energy": plan.min_energy.energy, "oracle_steps": plan.min_energy.steps,
        "error": None if proc.returncode in (0, 143) else err.strip().splitlines()[-1:],
    }


def run_sb3(scenario: str, seed: int, cap: float) -> dict:
    from benchmarks.peers.sb3_dqn import load_terrain, run_sb3_dqn

    terrain, percent = SCENARIOS[scenario]
    r = run_sb3_dqn(load_terrain(terrain, percent), seed, wall_cap_s=cap, max_frames=10_000_000)
    return {"agent": "sb3", "scenario": scenario, "seed": seed, "reached_optimal": r["reached_optimal"],
            "seconds": r["seconds"] if r["reached_optimal"] else None,
            "frames": r["frames"] if r["reached_optimal"] else None, "frames_total": r["frames"],
            "oracle_energy": r["oracle_energy"], "oracle_steps": r["oracle_steps"]}


def _median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def table(rows: list[dict], agents: list[str], scenarios: list[str], cap: float) -> str:
    head = "| scenario | " + " | ".join(f"{a}: optimal / median s / median frames" for a in agents)
    head += " | speed-up of fast vs " + ", ".join(a for a in agents if a != "fast") + " |"
    lines = [head, "|" + "---|" * (len(agents) + 2)]
    for sc in scenarios:
        cells, med = [], {}
        for a in agents:
            rs = [r for r in rows if r["agent"] == a and r["scenario"] == sc]
            ok = [r for r in rs if r["reached_optimal"]]
            med[a] = _median([r["seconds"] for r in ok]) if len(ok) * 2 > len(rs) else None
            fr = _median([r["frames"] for r in ok])
            cells.append(f"{len(ok)}/{len(rs)} / " + (f"{med[a]:.1f}" if med[a] is not None else f"> {cap:g} (cap)")
                         + " / " + (f"{fr:,.0f}" if fr is not None else "—"))
        ratios = []
        for a in agents:
            if a == "fast" or med.get("fast") is None:
                continue
            ratios.append(f"{med[a] / med['fast']:.1f}x" if med[a] is not None else f"> {cap / med['fast']:.0f}x")
        lines.append(f"| {sc} | " + " | ".join(cells) + " | " + (", ".join(ratios) or "—") + " |")
    fast = [r for r in rows if r["agent"] == "fast" and r["scenario"] in scenarios]
    if fast:
        stop = [r["stopped_by_itself_s"] for r in fast if r.get("stopped_by_itself_s") is not None]
        lines += ["", "agent=tabular where its own stopping rule ended the run: "
                  f"{sum(r['final_optimal'] for r in fast)}/{len(fast)} runs ended on an optimal path; "
                  "median training time to that stop "
                  f"{_median(stop) or float('nan'):.1f} s."]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--agents", nargs="+", default=["fast", "paper", "sb3"])
    p.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    p.add_argument("--cap", type=float, default=60.0, help="wall seconds per run")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "agents_vs_peers")
    args = p.parse_args()
    os.environ.setdefault("RL_WARNINGS", "False")
    raw = args.out.with_suffix(".jsonl")
    raw.parent.mkdir(parents=True, exist_ok=True)
    rows = [json.loads(line) for line in raw.read_text().splitlines()] if raw.exists() else []
    done = {(r["agent"], r["scenario"], r["seed"]) for r in rows}
    for sc in args.scenarios:
        for a in args.agents:
            for seed in args.seeds:
                if (a, sc, seed) in done:
                    continue  # resumable: an interrupted benchmark keeps what it measured
                r = run_sb3(sc, seed, args.cap) if a == "sb3" else run_ours(a, sc, seed, args.cap)
                r["cap"] = args.cap
                rows.append(r)
                with raw.open("a") as f:
                    f.write(json.dumps(r) + "\n")
                print(json.dumps(r), flush=True)
    md = args.out.with_suffix(".md")
    md.write_text(
        "# Time to the min-energy optimum: agent=tabular against the paper's agent and SB3 DQN\n\n"
        f"Measured {time.strftime('%Y-%m-%d')} on {platform.machine()} ({os.cpu_count()} cores), one torch thread, "
        f"cap {args.cap:g} s per run. Optimal = energy equal to the oracle's and steps <= 1.05 x its steps. "
        "Median seconds/frames over the seeds that reached it (shown only when most did). Raw rows: "
        f"`{raw.name}`. Command: `python benchmarks/agents_vs_peers.py {' '.join(sys.argv[1:])}`\n\n"
        + table(rows, args.agents, args.scenarios, args.cap) + "\n")
    print(md.read_text())


if __name__ == "__main__":
    main()
