"""How many seeds' greedy paths are min-energy optimal at each evaluation, per map and condition
(issue 22 §4): the bar's runs as curves, one panel per map, one line per condition.

    python experiments/repaired/curves.py --out FIG.png NAME=TRIAL_DIR[,TRIAL_DIR ...] [NAME=...]

Each ``NAME=DIRS`` is one condition (say ``candidate=results/bar/terrainB,results/bar/perturb4pct``);
its jobs are read as ``trial_rows.py`` reads them (``DIR/MAP/seedS/evals.csv``) and pooled per map.
A point is the share of the condition's jobs on that map whose greedy evaluation at that frame
was min-energy optimal; the final point is the bar's count over its jobs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on the machines these run on
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from trial_rows import by_map  # noqa: E402

from hopper_rl.config import PAPER_EXPERIMENTS  # noqa: E402
from hopper_rl.search import optimal_row  # noqa: E402


def optimal_share(trials: list[Path]) -> dict[str, tuple[list[int], list[float], int]]:
    """Per map: the evaluation frames, the share of jobs optimal at each, and the number of jobs.
    Jobs of one map must share their evaluation frames (one protocol); anything else is refused."""
    out = {}
    for name, jobs in by_map(trials).items():
        frames = [int(r["frames"]) for r in jobs[0][1]]
        for evals, rows in jobs:
            if [int(r["frames"]) for r in rows] != frames:
                raise SystemExit(f"error: {evals} is not evaluated at the frames of {jobs[0][0]}: "
                                 "pool only jobs of one protocol")
        share = [sum(optimal_row(rows[i]) for _, rows in jobs) / len(jobs) for i in range(len(frames))]
        out[name] = (frames, share, len(jobs))
    return out


def condition(text: str) -> tuple[str, list[Path]]:
    name, sep, dirs = text.partition("=")
    if not sep or not name or not dirs:
        raise argparse.ArgumentTypeError(f"not NAME=DIR[,DIR ...]: {text!r}")
    return name, [Path(d) for d in dirs.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("conditions", nargs="+", type=condition, help="NAME=TRIAL_DIR[,TRIAL_DIR ...]")
    ap.add_argument("--out", type=Path, required=True, help="the figure (.png)")
    args = ap.parse_args()
    missing = [str(d) for _, dirs in args.conditions for d in dirs if not d.is_dir()]
    if missing:
        raise SystemExit(f"error: not a trial directory: {', '.join(missing)}")
    curves = {name: optimal_share(dirs) for name, dirs in args.conditions}
    # the paper's order first (PAPER_EXPERIMENTS), other maps (generated ones) after, by name
    order = {name: i for i, name in enumerate(PAPER_EXPERIMENTS)}
    maps = sorted({m for per_map in curves.values() for m in per_map}, key=lambda m: (order.get(m, len(order)), m))
    # at most four panels a row, so that seven maps stay readable; one colour per condition on every panel
    cols = min(4, len(maps))
    rows = -(-len(maps) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), sharey=True, squeeze=False)
    colour = {name: f"C{i}" for i, name in enumerate(curves)}
    for ax, m in zip(axes.flat, maps, strict=False):
        for name, per_map in curves.items():
            if m in per_map:
                frames, share, n = per_map[m]
                ax.plot([f / 1000 for f in frames], share, lw=1.2, color=colour[name],
                        label=f"{name}: {round(share[-1] * n)} of {n} at the end")
        ax.axhline(0.9, color="grey", lw=0.6, ls=":")  # the bar: 9 of 10
        ax.set(title=m, xlabel="frames (thousands)", ylim=(-0.02, 1.02))
        ax.legend(fontsize=7, loc="upper left")
    for ax in axes.flat[len(maps):]:
        ax.set_visible(False)
    for row in axes:
        row[0].set_ylabel("seeds min-energy optimal (share)")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(args.out)


if __name__ == "__main__":
    main()
