"""The README's rows for ``hopper_rl.search`` trials, read from each job's ``evals.csv`` (issue 22 §4).

    python experiments/repaired/trial_rows.py TRIAL_DIR [TRIAL_DIR ...] [--frames 200000] [--last 50]

For every job ``TRIAL_DIR/MAP/seedS/evals.csv`` (finished or not) it prints one table row: the last
greedy path (min-energy optimal with its energy, reaching with its energy gap, or not reaching),
how many greedy evaluations were optimal in all and among the last ``--last``, and the frame of the
first optimal one; then, per job, one character per evaluation from the middle of the run on
(``O`` optimal, ``.`` not): whether a path, once found, was held. A trial's name is its directory's.

    python experiments/repaired/trial_rows.py TRIAL_DIR [...] --stability [--last 50] [--near 12]

prints instead, per map over all the jobs given, how settled the greedy path is late in the run:
how often an optimal evaluation among the last ``--last`` is followed by one that is not, how many
of the last 20 are optimal, and how the others fail (a loop, and whether it starts within the
first ``--near`` moves; or a dearer path to the goal).

    python experiments/repaired/trial_rows.py TRIAL_DIR [...] --bar [--against 0/10]

prints the bar's row per map over all the jobs given (so pass one condition's trials): final
greedy paths min-energy optimal, k of n, with its exact 95 % interval (Clopper-Pearson), the
two-sided Fisher p against ``--against`` (the paper's agent: 0 of 10 on each of the seven
experiments at this protocol, VERDICT.md), the first optimal evaluation's median and range over
the jobs that had one, and ``late_optimal``'s mean (the search's score column: the optimal share
of the last quarter's evaluations).
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # analysis/, beside hopper_rl

from analysis.stats import clopper_pearson, fisher_exact_p  # noqa: E402
from hopper_rl.search import late_optimal_of, optimal_row  # noqa: E402


def thousands(n: int) -> str:
    return f"{n:,}".replace(",", " ")


def final_path(row: dict) -> str:
    if optimal_row(row):
        return f"**optimal** ({float(row['energy']):g})"
    if row["reached"] == "1":
        return f"reaches the goal (+{float(row['energy_gap']):g})"
    return "does not reach the goal"


def read_jobs(trial: Path) -> list[tuple[Path, list[dict]]]:
    """Each job's ``evals.csv`` (``TRIAL/MAP/seedS/``) and its rows, jobs without a row left out."""
    jobs = []
    for evals in sorted(trial.glob("*/seed*/evals.csv")):
        rows = list(csv.DictReader(evals.open()))
        if rows:
            jobs.append((evals, rows))
    return jobs


def job_rows(trial: Path) -> list[tuple[str, list[dict]]]:
    return [(f"{evals.parent.parent.name}, seed {evals.parent.name.removeprefix('seed')}", rows)
            for evals, rows in read_jobs(trial)]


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


def by_map(trials: list[Path]) -> dict[str, list[tuple[Path, list[dict]]]]:
    maps: dict[str, list[tuple[Path, list[dict]]]] = defaultdict(list)
    for trial in trials:
        for evals, rows in read_jobs(trial):
            maps[evals.parent.parent.name].append((evals, rows))
    return maps


def loop_start(path: list) -> int | None:
    """The move at which a greedy path first returns to a cell it visited (None: it never does)."""
    seen: dict[tuple, int] = {}
    for i, cell in enumerate(map(tuple, path)):
        if cell in seen:
            return seen[cell]
        seen[cell] = i
    return None


def stability(trials: list[Path], last: int, near: int) -> str:
    """Per map: ``| map | jobs | final optimal | lost after an optimal evaluation | optimal in the
    last 20 | not optimal in the last `last`: loops (within the first `near` moves) | dearer paths |``."""
    out = [f"| map | jobs | final optimal | lost after an optimal evaluation (last {last}) | optimal, last 20 | "
           f"not optimal (last {last}): loops (within {near} moves) | dearer paths |", "|---|---|---|---|---|---|---|"]
    for name, jobs in by_map(trials).items():
        held = lost = last20 = loops = loops_near = dearer = 0
        for _, rows in jobs:
            window = [optimal_row(r) for r in rows[-last:]]
            lost += sum(a and not b for a, b in zip(window[:-1], window[1:], strict=True))
            held += sum(window[:-1])
            last20 += sum(optimal_row(r) for r in rows[-20:])
            for r, optimal in zip(rows[-last:], window, strict=True):
                if optimal:
                    continue
                start = loop_start(json.loads(r["path"]))
                if start is not None:
                    loops += 1
                    loops_near += start < near
                elif r["reached"] == "1":
                    dearer += 1
        final = sum(optimal_row(rows[-1]) for _, rows in jobs)
        share = f"{lost} of {held} ({lost / held:.0%})" if held else "—"
        out.append(f"| {name} | {len(jobs)} | {final} | {share} | {last20} of {20 * len(jobs)} | "
                   f"{loops} ({loops_near}) | {dearer} |")
    return "\n".join(out)


def rate(x: float) -> str:
    """0 and 1 as such; otherwise two decimals, three where two would round to 0 or 1."""
    if x in (0.0, 1.0):
        return f"{x:g}"
    text = f"{x:.2f}"
    return f"{x:.3f}" if text in ("0.00", "1.00") else text


def bar(trials: list[Path], frames: int, against: tuple[int, int]) -> str:
    """Per map: ``| map | final optimal | 95 % interval | Fisher p against | first optimal, median
    (range) | late_optimal, mean |``; a job that has not reached ``frames`` is refused, not read."""
    out = [f"| map | final greedy path min-energy optimal | 95 % interval (Clopper–Pearson) | Fisher p against "
           f"{against[0]} of {against[1]} | first optimal evaluation, median (range) | `late_optimal`, mean |",
           "|---|---|---|---|---|---|"]
    for name, jobs in by_map(trials).items():
        unfinished = [str(evals) for evals, rows in jobs if int(rows[-1]["frames"]) < frames]
        if unfinished:
            raise SystemExit(f"error: --bar reads finished jobs only: {len(unfinished)} of {len(jobs)} on {name} "
                             f"have not reached {frames} frames (first: {unfinished[0]})")
        k, n = sum(optimal_row(rows[-1]) for _, rows in jobs), len(jobs)
        lo, hi = clopper_pearson(k, n)
        firsts = sorted(next(int(r["frames"]) for r in rows if optimal_row(r))
                        for _, rows in jobs if any(optimal_row(r) for r in rows))
        first = (f"{thousands(round(statistics.median(firsts)))} ({thousands(firsts[0])}–{thousands(firsts[-1])})"
                 if firsts else "—")
        late = [late_optimal_of(rows, frames) for _, rows in jobs]
        out.append(f"| {name} | {k} of {n} | {rate(lo)}–{rate(hi)} | {fisher_exact_p(k, n, *against):.2g} | "
                   f"{first} | {statistics.fmean(late):.2f} |")
    return "\n".join(out)


def counts(text: str) -> tuple[int, int]:
    k, _, n = text.partition("/")
    try:
        k_n = int(k), int(n)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not K/N: {text!r}") from None
    if not 0 <= k_n[0] <= k_n[1] or k_n[1] == 0:
        raise argparse.ArgumentTypeError(f"not K/N with 0 <= K <= N, N > 0: {text!r}")
    return k_n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trials", nargs="+", type=Path)
    ap.add_argument("--frames", type=int, default=200_000, help="the trial's frames (search.frames)")
    ap.add_argument("--last", type=int, default=50, help="the late window, in evaluations")
    ap.add_argument("--stability", action="store_true", help="per map: how settled the late greedy paths are")
    ap.add_argument("--near", type=int, default=12, help="--stability: a loop 'near the start' begins before this move")
    ap.add_argument("--bar", action="store_true",
                    help="per map: the bar's row (k of n, interval, Fisher p, first optimal)")
    ap.add_argument("--against", type=counts, default=(0, 10),
                    help="--bar: the count Fisher's test compares with (K/N)")
    args = ap.parse_args()
    missing = [str(t) for t in args.trials if not t.is_dir()]
    if missing:
        raise SystemExit(f"error: not a trial directory: {', '.join(missing)}")
    if args.bar:
        print(bar(args.trials, args.frames, args.against))
    elif args.stability:
        print(stability(args.trials, args.last, args.near))
    else:
        print(report(args.trials, args.frames, args.last))


if __name__ == "__main__":
    main()
