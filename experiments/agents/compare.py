"""The agent × replay sweep read by factor (§3.2.3: do Double DQN, the dueling head and PER improve
on DQN?): each improvement on against off, pooled over the other two factors' settings.

    python experiments/agents/compare.py SWEEP_DIR [--out experiments/agents/factors.md]

Per factor: seeds with a first success (k of n), mean frames to it, training episodes, success rate
of the last 100 training episodes (ε-greedy behaviour) and seeds whose final greedy path reaches the
target, and a two-sided Fisher exact test on the first-success counts (the one indicator that
varies enough to test; exact, from the hypergeometric distribution, no SciPy needed).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from math import comb
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments" / "protocol"))

from readings import behaviour, condition_of  # noqa: E402

FACTORS = {  # factor -> (the agents or replays with it on, those with it off)
    "Double DQN": (("agent=double", "agent=double_dueling"), ("agent=dqn", "agent=dueling")),
    "dueling head": (("agent=dueling", "agent=double_dueling"), ("agent=dqn", "agent=double")),
    "prioritized replay": (("replay=prioritized",), ("replay=uniform",)),
}


def fisher_exact(a: int, b: int, c: int, d: int) -> float:
    """Two-sided Fisher exact p for the table [[a, b], [c, d]]: the probability, with the margins
    fixed, of a table at most as likely as the observed one."""
    n, row, col = a + b + c + d, a + b, a + c

    def p(x: int) -> float:
        return comb(col, x) * comb(n - col, row - x) / comb(n, row)

    observed = p(a)
    tables = range(max(0, row + col - n), min(row, col) + 1)
    return min(1.0, sum(p(x) for x in tables if p(x) <= observed * (1 + 1e-9)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sweep", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    runs = [(d.parent, json.loads(d.read_text())) for d in sorted(args.sweep.glob("*/summary.json"))]
    lines = [f"# Each improvement on vs off, pooled ({len(runs)} runs of `{args.sweep}`)", "",
             f"`python experiments/agents/compare.py {args.sweep}`. k/n: seeds with a first success; "
             "mean frames over those; behaviour: success rate of the last 100 training episodes; p: two-sided "
             "Fisher exact test of the first-success counts, on against off.", "",
             "| factor | on: first success | off: first success | p | on: frames to first success | off | "
             "on: episodes | off | on: behaviour success | off | on: greedy reaches | off |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for factor, (on_keys, off_keys) in FACTORS.items():
        sides = []
        for keys in (on_keys, off_keys):
            chosen = [(d, s) for d, s in runs if any(k in condition_of(d).split() for k in keys)]
            first = [s["first_success"]["frames"] for _, s in chosen if s["first_success"]]
            beh = [b for b in (behaviour(d)[0] for d, _ in chosen) if b is not None]
            sides.append({"n": len(chosen), "k": len(first), "frames": first, "behaviour": beh,
                          "episodes": [s["episodes"] for _, s in chosen],
                          "greedy": sum(s["greedy"]["reached"] for _, s in chosen)})
        on, off = sides
        p = fisher_exact(on["k"], on["n"] - on["k"], off["k"], off["n"] - off["k"])

        def mean(v: list[float], digits: int = 0) -> str:
            return f"{statistics.fmean(v):,.{digits}f}" if v else "—"

        lines.append(f"| {factor} | {on['k']}/{on['n']} | {off['k']}/{off['n']} | {p:.3f} | {mean(on['frames'])} | "
                     f"{mean(off['frames'])} | {mean(on['episodes'])} | {mean(off['episodes'])} | "
                     f"{mean(on['behaviour'], 3)} | {mean(off['behaviour'], 3)} | {on['greedy']}/{on['n']} | "
                     f"{off['greedy']}/{off['n']} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
