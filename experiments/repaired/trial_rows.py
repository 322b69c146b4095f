"""The README's rows for ``hopper_rl.search`` trials, read from each job's ``evals.csv`` (issue 22 §4).

    python experiments/repaired/trial_rows.py TRIAL_DIR [TRIAL_DIR ...] [--frames 200000] [--last 50]

For every job ``TRIAL_DIR/MAP/seedS/evals.csv`` (finished or not) it prints one table row: the last
greedy path (min-energy optimal with its energy, reaching with its energy gap, or not reaching),
how many greedy evaluations were optimal in all and among the last ``--last``, and the frame of the
first optimal one; then, per job, one character per evaluation from the middle of the run on
(``O`` optimal, ``.`` not): whether a path, once found, was held. A trial's name is its directory's.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from hopper_rl.search import optimal_row


def thousands(n: int) -> str:
    return f"{n:,}".replace(",", " ")


def final_path(row: dict) -> str:
    if optimal_row(row):
        return f"**optimal** ({float(row['energy']):g})"
    if row["reached"] == "1":
        return f"reaches the goal (+{float(row['energy_gap']):g})"
    return "does not reach the goal"


def job_rows(trial: Path) -> list[tuple[str, list[dict]]]:
    jobs = []
    for evals in sorted(trial.glob("*/seed*/evals.csv")):
        rows = list(csv.DictReader(evals.open()))
        if rows:
            jobs.append((f"{evals.parent.parent.name}, seed {evals.parent.name.removeprefix('seed')}", rows))
    return jobs


def report(trials: list[Path], frames: int, last: int) -> str:
    table, strips = [], []
    for trial in trials:
        for job, rows in job_rows(trial):
            optimal = [r for r in rows if optimal_row(r)]
            late = [r for r in rows[-last:] if optimal_row(r)]
            first = thousands(int(optimal[0]["frames"])) if optimal else "—"
            done = int(rows[-1]["frames"])
            unfinished = "" if done >= frames else f" (at {thousands(done)} frames)"
            table.append(f"| `{trial.name}` | {job}{unfinished} | {final_path(rows[-1])} | {len(optimal)} | "
                         f"{len(late)} | {first} |")
            strip = "".join("O" if optimal_row(r) else "." for r in rows if int(r["frames"]) > frames // 2)
            strips.append(f"{trial.name} {job.replace(', seed ', '/'):<16} {strip}")
    head = (f"| trial | job | final greedy path | optimal evaluations, all | of the last {last} | "
            "first optimal evaluation (frame) |\n|---|---|---|---|---|---|")
    return "\n".join([head, *table, "", "```", *strips, "```"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trials", nargs="+", type=Path)
    ap.add_argument("--frames", type=int, default=200_000, help="the trial's frames (search.frames)")
    ap.add_argument("--last", type=int, default=50, help="the late window, in evaluations")
    args = ap.parse_args()
    missing = [str(t) for t in args.trials if not t.is_dir()]
    if missing:
        raise SystemExit(f"error: not a trial directory: {', '.join(missing)}")
    print(report(args.trials, args.frames, args.last))


if __name__ == "__main__":
    main()
