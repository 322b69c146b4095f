"""The table of an Optuna search over ``hopper_rl.search`` trials (issue 22 §4).

    python experiments/repaired/search_report.py SWEEP_DIR [--out experiments/repaired/search.md] \
        [--command "the command that ran the search"] [--commit SHA]

Reads every finished trial of the sweep (``SWEEP_DIR/LAUNCH-N/trial.json`` and the parameters Optuna
gave it, ``.hydra/overrides.yaml`` beside it; all launches of a continued study) and writes one row
per trial (its parameters, score, late optimal rate, min-energy optimal and reached counts per map,
first successes),
the best trial, and per parameter value the trials that had it and their best and mean score (the
sensitivity a search this small can show). A trial still running (no ``trial.json``) is listed as such, never scored.
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections import defaultdict
from pathlib import Path

import yaml


def trial_order(d: Path) -> tuple[str, int] | None:
    """A trial directory's place in the study: ``LAUNCH-N`` (conf/search.yaml's subdir: the launch's
    time, the job's number in it) or a bare ``N`` (the sweeper's default, sorted first); None for a
    directory that is not a trial's."""
    launch, _, num = d.name.rpartition("-")
    return (launch, int(num)) if num.isdigit() and (d / ".hydra" / "overrides.yaml").is_file() else None


def read_trials(sweep: Path) -> tuple[list[dict], list[str]]:
    """The finished trials, numbered in the order they ran across the study's launches, and the
    directories of the unfinished ones."""
    trials, running = [], []
    for d in sorted((p for p in sweep.iterdir() if p.is_dir() and trial_order(p)), key=trial_order):
        overrides = yaml.safe_load((d / ".hydra" / "overrides.yaml").read_text())
        params = dict(o.split("=", 1) for o in overrides)
        if not (d / "trial.json").is_file():
            running.append(d.name)
            continue
        trials.append({"number": len(trials), "dir": d.name, "params": params,
                       **json.loads((d / "trial.json").read_text())})
    return trials, running


def searched(sweep: Path) -> set[str] | None:
    """The names of the search space's parameters (the sweeper's ``params`` in the first trial's
    ``.hydra/hydra.yaml``), or None when the sweep has no such record."""
    for d in sorted(sweep.glob("*/.hydra/hydra.yaml")):
        params = (yaml.safe_load(d.read_text()) or {}).get("hydra", {}).get("sweeper", {}).get("params")
        return set(params) if params else None
    return None


def shown(value: str) -> str:
    """A parameter's value as the tables show it: floats to 3 significant digits."""
    try:
        return value if float(value) == int(float(value)) else f"{float(value):.3g}"
    except ValueError:
        return value


def buckets(values: list[str]) -> dict[str, str] | None:
    """For a continuous parameter (more than 4 distinct floats): each value's half of the trials,
    split at the median; None for a categorical one."""
    try:
        nums = sorted({float(v) for v in values})
    except ValueError:
        return None
    if len(nums) <= 4:
        return None
    mid = statistics.median(nums)
    return {v: (f"<= {mid:.3g}" if float(v) <= mid else f"> {mid:.3g}") for v in values}


def late_cell(trial: dict) -> str:
    """The trial's ``late_optimal_rate`` (its jobs' mean fraction of min-energy optimal greedy
    evaluations in the last quarter of their frames, :func:`hopper_rl.search.late_optimal`): how
    steadily the final path was optimal, which the score (the last evaluation only) cannot show;
    "—" for a trial recorded before it was kept, or whose jobs had no evaluation there."""
    rate = trial.get("late_optimal_rate")
    return "—" if rate is None else f"{rate:.3f}"


def per_map(trial: dict) -> dict[str, dict]:
    maps: dict[str, dict] = {}
    for j in trial["per_job"]:
        m = maps.setdefault(j["job"].split("/")[0], {"n": 0, "optimal": 0, "reached": 0, "first": []})
        m["n"] += 1
        m["optimal"] += j["optimal"]
        m["reached"] += j["reached"]
        m["first"].append(None if j["first_success"] is None else j["first_success"]["frames"])
    return maps


def report(sweep: Path, command: str, commit: str) -> str:
    trials, running = read_trials(sweep)
    if not trials:
        raise SystemExit(f"error: no finished trial (trial.json) in {sweep}")
    space = searched(sweep)  # the sweeper's parameters; the command line's fixed ones are in `command`
    keys = sorted(k for k in {k for t in trials for k in t["params"]} if space is None or k in space)
    maps = sorted({m for t in trials for m in per_map(t)})
    out = ["# The search for a repaired paper agent (issue 22 §4)", "",
           f"Made by `python experiments/repaired/search_report.py {sweep.name}` from the sweep of", "",
           "```bash", command, "```", "",
           f"on the engine of commit `{commit}`. One trial = {trials[0]['jobs'] // max(len(maps), 1)} seeds × "
           f"{', '.join(maps)} × {trials[0]['frames']:,} frames, trained as one vectorised group "
           "(`hopper_rl.search`); its score is the fraction of its jobs whose final greedy path is min-energy "
           "optimal, plus 1/100 of the fraction that reach the goal (a tie-break); *late optimal* is the mean "
           "over its jobs of the fraction of greedy evaluations in the last quarter of the frames that were "
           "min-energy optimal (not scored). The oracle only scores. "
           f"Finished trials: {len(trials)}" + (f"; still running or stopped: {', '.join(running)}"
                                                if running else "") + ".", ""]
    head = ["trial", "directory", *keys, "score", "late optimal"] + [f"{m}: optimal / reached" for m in maps] + [
        f"{m}: first success (frames, per seed)" for m in maps]
    out += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for t in trials:
        pm = per_map(t)
        cells = [str(t["number"]), f"`{t['dir']}`", *(shown(t["params"].get(k, "—")) for k in keys),
                 f"{t['score']:.3f}", late_cell(t)]
        cells += [f"{pm[m]['optimal']}/{pm[m]['n']} / {pm[m]['reached']}/{pm[m]['n']}" if m in pm else "—"
                  for m in maps]
        cells += [", ".join("—" if f is None else f"{f:,}" for f in pm[m]["first"]) if m in pm else "—"
                  for m in maps]
        out.append("| " + " | ".join(cells) + " |")
    best = max(trials, key=lambda t: t["score"])
    total_opt = sum(j["optimal"] for t in trials for j in t["per_job"])
    total_reached = sum(j["reached"] for t in trials for j in t["per_job"])
    jobs = sum(len(t["per_job"]) for t in trials)
    out += ["", f"**Best trial: {best['number']}, score {best['score']:.3f}** "
            f"({', '.join(f'{k}={shown(v)}' for k, v in sorted(best['params'].items()) if k in keys)}). Over all "
            f"{len(trials)} trials: {total_opt} of {jobs} jobs min-energy optimal, {total_reached} of {jobs} "
            "reach the goal.", "", "## Sensitivity (per parameter value: trials, best score, mean score)", ""]
    out += ["| parameter | value | trials | best | mean |", "|---|---|---|---|---|"]
    for k in keys:
        groups: dict[str, list[float]] = defaultdict(list)
        half = buckets([t["params"][k] for t in trials if k in t["params"]])
        for t in trials:
            if k in t["params"]:
                groups[half[t["params"][k]] if half else shown(t["params"][k])].append(t["score"])
        for v, scores in sorted(groups.items()):
            out.append(f"| {k} | {v} | {len(scores)} | {max(scores):.3f} | {statistics.fmean(scores):.3f} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sweep", type=Path)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "search.md")
    ap.add_argument("--command", default="python -m hopper_rl.search -m hydra/sweeper=repaired")
    ap.add_argument("--commit", default="unknown")
    a = ap.parse_args(argv)
    if not a.sweep.is_dir():
        raise SystemExit(f"error: no sweep directory {a.sweep}")
    a.out.write_text(report(a.sweep, a.command, a.commit))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
