"""``python -m analysis PATH [--out DIR]``: figures and Table 3 from a run or a sweep directory.

PATH is a run directory (``outputs/DATE/TIME``), a sweep directory (``multirun/DATE/TIME``, or
whatever ``hydra.sweep.dir`` was), or a folder holding several of them. Writes into DIR (default
``PATH/analysis``): ``report.md`` (the table, failed or missing jobs, the figures), ``table3.md``,
``table3.json`` (every per-seed value behind the table) and, per condition, PNG figures. Exits 2
with one ``error: ...`` line when PATH holds no runs; failed jobs are reported, not fatal.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

from analysis import figures as F
from analysis.load import Collection, Run, collect, config_differences, slug
from analysis.table import group_rows, json_ready, markdown
from hopper_rl.errors import HopperError, exit_on_error

# Which of the paper's figures each plot corresponds to, by terrain name (the paper's §4: Figs. 9-21).
PAPER_FIGS = {
    "discrete": {"levels": "Fig. 9", "terrain3d": "Fig. 9 (3-D)", "paths": "Fig. 10", "steps": "Figs. 11-12",
                 "qtarget": "Fig. 13"},
    "discrete_paper": {"levels": "Fig. 9", "terrain3d": "Fig. 9 (3-D)", "paths": "Fig. 10", "steps": "Figs. 11-12",
                       "qtarget": "Fig. 13"},  # the stand-in with Fig. 9's character: the same figures
    "A": {"levels": "Fig. 15 left", "terrain3d": "Fig. 14 left", "paths": "Fig. 16", "steps": "Fig. 19",
          "qtarget": "Fig. 18 left"},
    "B": {"levels": "Fig. 15 right", "terrain3d": "Fig. 14 right", "paths": "Fig. 17", "steps": "Fig. 20",
          "qtarget": "Fig. 18 right"},
    "B+": {"levels": "Fig. 21", "terrain3d": "Fig. 14 right, perturbed", "paths": "Fig. 21", "steps": "cf. Fig. 20",
           "qtarget": "cf. Fig. 18 right"},
}


# What the paper's episode figures show, in its own words (§4.1, §4.2.1) and Table 3: its figures are
# images without published data, so the reading beside ours is the text's, not numbers read off a plot
_STEPS_DISCRETE = ("Figs. 11-12: \"rapid convergence of the number of steps with training episodes\"; over the "
                   "first 400 episodes (Fig. 12) the steps \"change sharply\"; at the final stage they \"do not "
                   "change\", which \"may indicate convergence\" on the 48-step path of Fig. 10.")
_STEPS_TERRAIN = ("Figs. 19-20: steps per episode fall as the agent learns and the DRL architecture \"may converge "
                  "on an optimal trajectory\"; \"major variations in the early stages\" (topography, ε-greedy), "
                  "\"occasional, large variations\" in the middle and late stages.")
_QTARGET = ("Figs. 13, 18: each point is the accumulated Qtarget of an episode (\"the converged cumulative "
            "return\"); the points show its \"gradual rise\" over training.")
PAPER_READINGS = {
    "discrete": {"steps": _STEPS_DISCRETE, "qtarget": _QTARGET},
    "discrete_paper": {"steps": _STEPS_DISCRETE, "qtarget": _QTARGET},
    "A": {"steps": _STEPS_TERRAIN, "qtarget": _QTARGET},
    "B": {"steps": _STEPS_TERRAIN, "qtarget": _QTARGET},
    "B+": {"steps": _STEPS_TERRAIN + " Table 3 (B + 1-4 %, one run each): converged after 4,296-7,665 episodes.",
           "qtarget": _QTARGET},
}


def paper_readings(terrain_name: str) -> dict[str, str]:
    key = "B+" if terrain_name.startswith("B+") else terrain_name
    return PAPER_READINGS.get(key, {})


def paper_figs(terrain_name: str) -> dict[str, str]:
    key = "B+" if terrain_name.startswith("B+") else terrain_name
    return PAPER_FIGS.get(key, {})


Figures = list[tuple[str, Path]]  # (caption, file)


def group_figures(condition: str, runs: list[Run], out: Path,
                  terrain_figs: dict[str, Figures] | None = None) -> tuple[Figures, str | None]:
    """All figures of one condition; returns (caption, file) pairs and an error note, if any."""
    stem = slug(condition)
    try:
        terrain = F.terrain_of(runs[0])
    except HopperError as exc:  # e.g. a map file that has moved since the run
        return [], f"{condition}: terrain not rebuilt ({exc}); map figures left out"
    figs = paper_figs(terrain.name)
    readings = paper_readings(terrain.name)
    seeds = ", ".join(str(r.seed) for r in runs)
    head = f"{condition} — terrain {terrain.name}, seeds {seeds}"

    def cap(kind: str, text: str) -> str:
        ref = figs.get(kind)
        return f"{text} (paper: {ref})" if ref else text

    # The map figures depend on the terrain only: drawn once per distinct map, shared by conditions
    terrain_figs = {} if terrain_figs is None else terrain_figs
    key = f"{terrain.name}|{hashlib.sha1(terrain.levels.tobytes()).hexdigest()[:8]}|{terrain.start}|{terrain.goal}"
    if key not in terrain_figs:
        tstem = slug(f"terrain_{terrain.name}") + ("" if not terrain_figs else f"_{len(terrain_figs)}")
        terrain_figs[key] = [
            (cap("levels", f"level map of {terrain.name}"),
             F.fig_levels(terrain, out / f"{tstem}__levels.png", f"terrain {terrain.name}: level map")),
            (cap("terrain3d", f"3-D terrain {terrain.name}"),
             F.fig_terrain3d(terrain, out / f"{tstem}__terrain3d.png", f"terrain {terrain.name}: 3-D")),
        ]
    made = [
        *terrain_figs[key],
        (cap("paths", "final greedy paths vs the oracle"),
         F.fig_paths(terrain, runs, out / f"{stem}__paths.png", f"{head}\nfinal greedy paths")),
        (cap("steps", "steps per episode"),
         F.fig_episode_metric(runs, "steps", "steps", out / f"{stem}__steps.png", f"{head}\nsteps per episode",
                              reading=readings.get("steps"),
                              optimum=_optimum_steps(runs[0]))),
        (cap("qtarget", "accumulated Qtarget per episode"),
         F.fig_episode_metric(runs, "qtarget", "accumulated Qtarget", out / f"{stem}__qtarget.png",
                              f"{head}\naccumulated Qtarget per episode", reading=readings.get("qtarget"))),
        ("greedy path's energy gap to the oracle over training (not in the paper)",
         F.fig_energy_gap(runs, out / f"{stem}__energy_gap.png", f"{head}\nenergy gap of the greedy path")),
    ]
    return made, None


def _optimum_steps(run: Run) -> float | None:
    steps = (run.summary.get("oracle") or {}).get("min_energy_steps")
    return None if steps is None else float(steps)


def problems_markdown(col: Collection) -> str:
    if not col.problems:
        return ""
    lines = [f"**{len(col.problems)} job(s) without results** (left out of the table and figures):", ""]
    for p in col.problems:
        lines.append(f"- job `{p.job}`{' (' + ' '.join(p.overrides) + ')' if p.overrides else ''}: {p.reason}")
    return "\n".join(lines) + "\n"


def report(path: Path, out: Path | None = None, figures: bool = True) -> dict[str, Any]:
    """Read ``path``, write the report into ``out``; returns what was written (for tests and scripts)."""
    col = collect(path)
    out = Path(out) if out is not None else Path(path) / "analysis"
    out.mkdir(parents=True, exist_ok=True)
    rows = group_rows(col)
    table = markdown(rows) if rows else "_no finished runs_\n"
    (out / "table3.md").write_text(table)
    (out / "table3.json").write_text(json.dumps({"rows": json_ready(rows), "problems": [
        {"job": p.job, "overrides": p.overrides, "reason": p.reason} for p in col.problems],
        "expected_jobs": col.expected_jobs}, indent=2) + "\n")

    parts = [f"# Analysis of `{path}`", "",
             f"{col.kind}: {len(col.runs)} finished run(s)"
             + (f" of {col.expected_jobs} expected" if col.expected_jobs else "") + ".",
             *([f"Shared by all runs: `{' '.join(col.common_overrides())}`."]
               if col.common_overrides() and len(col.groups()) > 1 else []), "",
             problems_markdown(col), "## Table 3 indicators", "",
             "1: frames to the first training episode that reached the goal; 2: its wall seconds; "
             "3: the episode from which the greedy path stayed the same (reaching the goal) to the end. "
             "Mean ± sample sd over seeds; a null indicator is shown as not reached, never filled in. "
             "Gaps of the final greedy path to the oracle: energy above the min-energy path (the path the paper "
             "calls optimal; seeds whose path reaches the goal) and the γ-discounted optimum's return minus the "
             "greedy episode's (the objective the agent optimises); the paper's figures show neither (they plot "
             "steps and accumulated Qtarget). "
             "Paper: Jiang et al. 2020, Table 3 (terrain B perturbed, one run each).", "", table]
    notes: list[str] = []
    written: list[Path] = []
    for condition, runs in col.groups().items():
        diffs = config_differences(runs)
        if diffs:
            notes.append(f"{condition}: its seeds ran with different configs (a config file changed during "
                         f"the sweep?): {'; '.join(diffs)}")
    if figures:
        terrain_figs: dict[str, Figures] = {}
        for condition, runs in col.groups().items():
            made, note = group_figures(condition, runs, out, terrain_figs)
            if note:
                notes.append(note)
            parts += [f"## {condition}", ""]
            for caption, file in made:
                if file not in written:
                    written.append(file)
                parts += [f"**{caption}**", "", f"![{caption}]({file.name})", ""]
    if notes:
        parts += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    (out / "report.md").write_text("\n".join(parts))
    return {"out": out, "rows": rows, "problems": col.problems, "figures": written, "collection": col}


@exit_on_error
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis", description=__doc__.split("\n\n")[0])
    parser.add_argument("path", type=Path, help="a run directory, a sweep directory, or a folder of them")
    parser.add_argument("--out", type=Path, default=None, help="where to write (default: PATH/analysis)")
    parser.add_argument("--no-figures", action="store_true", help="only the tables")
    args = parser.parse_args(argv)
    result = report(args.path, args.out, figures=not args.no_figures)
    for p in result["problems"]:
        print(f"warning: job {p.job}: {p.reason}", file=sys.stderr)
    print(f"{len(result['rows'])} condition(s), {len(result['figures'])} figure(s), "
          f"{len(result['problems'])} job(s) without results -> {result['out'] / 'report.md'}")
    return 0
