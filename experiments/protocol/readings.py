"""The paper's protocol, read two ways: the ε-greedy behaviour its figures show, and the greedy path.

Reads a sweep of ``python -m hopper_rl.run`` jobs (any launcher) and writes one Markdown table per
experiment: first success (Table 3's indicators 1-2, beside the paper's), the greedy path at the end
(reached / min-energy optimal / how it fails: a loop, a hazard, the step cap), how many of the
periodic greedy evaluations during the run reached the goal, both gaps to the
oracle (min energy, and the γ-discounted return the agent actually optimises; ``summary["gaps"]``),
the converged episode (indicator 3, greedy reading), and the behaviour reading: success rate and
median steps of the last 100 training episodes (ε = 0.1) against the min-energy path's steps.

    python experiments/protocol/readings.py SWEEP_DIR --out experiments/protocol/readings.md
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from hopper_rl.evaluate import run_gaps  # noqa: E402
from hopper_rl.train.report import PAPER_TABLE3  # noqa: E402

LAST = 100  # training episodes in the behaviour reading


def greedy_failure(summary: dict) -> str:
    """How the final greedy path ends: reached, loop (revisits a cell), or stops short (hazard or cap)."""
    g = summary["greedy"]
    if g["reached"]:
        return "reached"
    path = [tuple(c) for c in g["path"]]
    return "loop" if path[-1] in path[:-1] else "hazard or cap"


def behaviour(run_dir: Path) -> tuple[float | None, float | None]:
    with (run_dir / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))[-LAST:]
    if not rows:
        return None, None
    return (sum(int(r["success"]) for r in rows) / len(rows), statistics.median(int(r["steps"]) for r in rows))


# overrides that do not change what is learned (or that vary within one condition: the seed)
NOT_A_CONDITION = ("seed=", "progress=", "record.mode=", "hydra.")


def greedy_evaluations(run_dir: Path) -> tuple[int, int]:
    """``(evaluations whose greedy path reached the goal, evaluations)`` over the whole run (evals.csv)."""
    with (run_dir / "evals.csv").open() as f:
        rows = list(csv.DictReader(f))
    return sum(int(r["reached"]) for r in rows), len(rows)


def _overrides(run_dir: Path) -> list[str]:
    return [line.removeprefix("- ").strip().strip("'\"")
            for line in (run_dir / ".hydra" / "overrides.yaml").read_text().splitlines() if line.strip()]


def experiment_of(run_dir: Path) -> str:
    """The run's ``+exp`` name (``default`` without one)."""
    return next((o.split("+exp=")[1] for o in _overrides(run_dir) if o.startswith("+exp=")), "default")


def condition_of(run_dir: Path) -> str:
    """The run's condition: its ``+exp`` name, followed by any other override that changes what is
    learned (``terrainB agent=dqn replay=uniform``), so one sweep over agents, replays or budgets
    gives one row per condition."""
    rest = [o for o in _overrides(run_dir) if not o.startswith(("+exp=", *NOT_A_CONDITION))]
    return " ".join([experiment_of(run_dir), *rest])


def fmt(values: list[float], digits: int = 0) -> str:
    if not values:
        return "—"
    mean = statistics.fmean(values)
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{mean:,.{digits}f} ± {sd:,.{digits}f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sweep", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    runs = defaultdict(list)
    for summary_path in sorted(args.sweep.glob("*/summary.json")):
        run_dir = summary_path.parent
        runs[condition_of(run_dir)].append((run_dir, json.loads(summary_path.read_text())))
    lines = [f"# The paper's protocol, two readings ({sum(map(len, runs.values()))} runs)", "",
             f"`python experiments/protocol/readings.py {args.sweep} --out {args.out}`. Mean ± sd over seeds; "
             "'k/n' counts seeds. Energy gap: the final greedy path's energy above the min-energy optimum "
             "(reached paths only): the objective of the mission and the path the paper calls optimal. Discounted "
             "gap: the oracle's optimal γ-discounted return from the start minus the greedy episode's (a loop "
             "flown round to the step cap): the objective the agent optimises. Both from `summary.json`'s `gaps` "
             "(or, for runs written before it had them, the same numbers from the run's checkpoint, "
             "`hopper_rl.evaluate.score_run`). The paper's figures show neither gap: they plot steps per episode "
             f"and accumulated Qtarget. Behaviour: the last {LAST} training episodes (ε-greedy). Evaluations: "
             "the greedy path every `eval.every_frames` frames during the run, counted over all seeds.", "",
             "| experiment | frames | first success (k/n) | frames to first success | paper | greedy reaches goal | "
             "min-energy optimal | greedy fails by | evaluations reaching the goal (all seeds) | energy gap | "
             "discounted gap | converged episode (greedy) | "
             "episodes | behaviour: success, last 100 | behaviour: median steps (optimum) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in sorted(runs, key=lambda n: (n.split()[0], n)):
        rs = runs[name]
        s = [x[1] for x in rs]
        n = len(s)
        first = [x["first_success"]["frames"] for x in s if x["first_success"]]
        pct = int(name[7]) if name.startswith("perturb") else None  # Table 3's row
        paper = PAPER_TABLE3[pct]["frames"] if pct in PAPER_TABLE3 else None
        reached = [x for x in s if x["greedy"]["reached"]]
        fails = defaultdict(int)
        for x in s:
            if not x["greedy"]["reached"]:
                fails[greedy_failure(x)] += 1
        both = [run_gaps(d, x) for d, x in rs]
        gaps = [g["energy"] for g in both if g["energy"] is not None]
        dgaps = [g["discounted"] for g in both]
        conv = [x["converged_episode"] for x in s if x["converged_episode"] is not None]
        beh = [behaviour(d) for d, _ in rs]
        evals = [greedy_evaluations(d) for d, _ in rs]
        succ = [b[0] for b in beh if b[0] is not None]
        steps = [b[1] for b in beh if b[1] is not None]
        lines.append(
            f"| {name} | {s[0]['frames']:,} | {len(first)}/{n} | {fmt(first)} | {paper or '—'} | {len(reached)}/{n} | "
            f"{sum(x['optimal'] for x in s)}/{n} | {', '.join(f'{k} {v}' for k, v in sorted(fails.items())) or '—'} | "
            f"{sum(e[0] for e in evals):,} of {sum(e[1] for e in evals):,} | "
            f"{fmt(gaps, 2)} | {fmt(dgaps, 3)} | {len(conv)}/{n}: {fmt(conv)} | {fmt([x['episodes'] for x in s])} | "
            f"{fmt(succ, 2)} | {fmt(steps)} ({s[0]['oracle']['min_energy_steps']}) |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
