"""Score the §4 pilot's runs (experiments/repaired/run.py): per candidate and map, how many seeds'
final greedy path reaches the goal and is min-energy optimal (``summary.json``: ``greedy.reached``,
``optimal``, which the oracle scores after training). A group stopped before its budget has no
summary: its row reads the last greedy evaluation in ``evals.csv`` instead, and says at which frame.

    python experiments/repaired/score.py multirun/repaired [--md table.md]
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import yaml


def _map(run: Path) -> str:
    overrides = yaml.safe_load((run / ".hydra" / "overrides.yaml").read_text())
    return next(o.split("=", 1)[1] for o in overrides if o.startswith("+exp="))


def _last_eval(run: Path) -> dict | None:
    path = run / "evals.csv"
    if not path.exists():
        return None
    rows = list(csv.DictReader(path.open()))
    return rows[-1] if rows else None


def _episodes(run: Path) -> tuple[int | None, float | None]:
    """The first training success's frame and the last episode's mean TD target per step (its
    accumulated ``qtarget`` over its steps: beside the objective's largest value, whether Q blew up)."""
    path = run / "episodes.csv"
    if not path.exists():
        return None, None
    rows = list(csv.DictReader(path.open()))
    first = next((int(r["frames"]) for r in rows if r["success"] == "1"), None)
    last = rows[-1] if rows else None
    return first, None if last is None else float(last["qtarget"]) / max(1, int(last["steps"]))


def score(root: Path) -> list[dict]:
    """One row per candidate and map: seeds, how many finished, greedy reached / optimal, frames."""
    rows = []
    for cand in sorted(p for p in root.iterdir() if p.is_dir()):
        runs: dict[str, list[Path]] = {}
        for run in sorted((p for p in cand.iterdir() if (p / ".hydra").is_dir()), key=lambda p: int(p.name)):
            runs.setdefault(_map(run), []).append(run)
        for exp, group in runs.items():
            row = {"candidate": cand.name, "map": exp, "seeds": len(group), "finished": 0, "reached": 0,
                   "optimal": 0, "first_success": [], "frames": [], "wall_s": [], "evals_reached": 0,
                   "evals": 0, "td_per_step": []}
            for run in group:
                first, td = _episodes(run)
                row["td_per_step"].append(td)
                if (run / "evals.csv").exists():
                    evs = list(csv.DictReader((run / "evals.csv").open()))
                    row["evals"] += len(evs)
                    row["evals_reached"] += sum(e["reached"] == "1" for e in evs)
                s = run / "summary.json"
                if s.exists():
                    sm = json.loads(s.read_text())
                    row["finished"] += 1
                    row["reached"] += bool(sm["greedy"]["reached"])
                    row["optimal"] += bool(sm["optimal"])
                    row["first_success"].append(sm["first_success"])
                    row["frames"].append(sm["frames"])
                    row["wall_s"].append(sm["wall_seconds"])
                else:  # stopped early (resumable checkpoint): its last greedy evaluation
                    ev = _last_eval(run)
                    if ev is None:
                        continue
                    row["reached"] += ev["reached"] == "1"
                    gap = ev["energy_gap"]
                    row["optimal"] += ev["reached"] == "1" and gap != "" and abs(float(gap)) < 1e-9
                    row["frames"].append(int(ev["frames"]))
                    row["first_success"].append(first)
            rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| candidate | map | greedy reaches goal | min-energy optimal | frames (per seed) | first success "
             "(frame, per seed) | greedy evaluations reaching the goal (all seeds) | last episode's TD target "
             "per step (per seed) | source |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        n = r["seeds"]
        fs = ", ".join("—" if f is None else f"{f:,}" for f in r["first_success"]) or "—"
        frames = sorted(set(r["frames"]))
        src = ("summary.json" if r["finished"] == n else
               f"evals.csv, last greedy evaluation ({r['finished']}/{n} finished)")
        lines.append(f"| {r['candidate']} | {r['map']} | {r['reached']}/{n} | {r['optimal']}/{n} | "
                     f"{', '.join(f'{f:,}' for f in frames) or '—'} | {fs} | {r['evals_reached']}/{r['evals']} | "
                     f"{', '.join('—' if t is None else f'{t:.3g}' for t in r['td_per_step'])} | {src} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--md", type=Path, default=None)
    args = ap.parse_args(argv)
    text = markdown(score(args.root))
    if args.md:
        args.md.write_text(text)
    print(text, end="")


if __name__ == "__main__":
    main()
