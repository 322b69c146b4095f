"""``python -m analysis.view SWEEP_DIR [--out FILE.rrd]``: a whole sweep as one Rerun recording.

Reads every finished job under a sweep (or run) directory -- any launcher's output: basic, joblib,
submitit (local or Slurm), Ray, or one folder holding several sweeps -- through
:func:`analysis.load.collect`, and writes one ``.rrd`` (default ``SWEEP_DIR/sweep.rrd``) that shows:

- every job's steps per episode, accumulated Qtarget, success rate (rolling mean over 100
  episodes) and the greedy path's energy gap to the oracle, overlaid on shared axes, one plot per
  metric; jobs are grouped (and coloured) by the overrides that differ between conditions, the
  seeds of one condition share its colour;
- per condition with several seeds, a median band: the median over seeds at each episode, and the
  25th/75th percentiles as thinner lines;
- one level map per terrain with the oracle's min-energy path and every job's final greedy path.

Entities (for tools that read the file back): ``<metric>/<condition>/job_<job>`` (one row per
episode, or per evaluation for ``energy_gap``), ``<metric>/<condition>/median|q25|q75``,
``maps/<terrain>/image``, ``maps/<terrain>/oracle``, ``maps/<terrain>/greedy/<condition>/job_<job>``.
Metric rows sit on the ``episode`` timeline (and ``frame`` for a job's own rows).

Prints the command that opens the file. Jobs that failed or did not finish are listed on stderr
(``warning: job N: ...``) and left out; no finished job at all is an error (exit 2). The file is
written to a temporary name and renamed, so an existing recording is never left half-written.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from analysis.load import Collection, Run, collect, slug
from hopper_rl.errors import HopperError, exit_on_error
from hopper_rl.record import colours as pal
from hopper_rl.record.geometry import cell_centres
from hopper_rl.terrain import Terrain, make_terrain

APPLICATION_ID = "hopper_rl_sweep"
SUCCESS_WINDOW = 100  # episodes, as in the per-run recording's success_rate
# metric -> (plot title, source): episodes.csv columns, or the evaluations' energy gap
METRICS = {
    "steps": "steps per episode",
    "qtarget": "accumulated Qtarget per episode",
    "success_rate": f"success rate (last {SUCCESS_WINDOW} episodes)",
    "energy_gap": "greedy path: energy gap to the oracle (evaluations)",
}
# matplotlib's tab10: distinct, and familiar from the analysis figures
PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
COLOUR_NAMES = ["blue", "orange", "green", "red", "purple", "brown", "pink", "grey", "olive", "cyan"]
KEY_MAX = 6  # conditions named in the views' titles; more: hover a line for its name


def rolling_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values at each position (fewer at the start)."""
    x = np.where(np.isfinite(x), x, 0.0)
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(1, len(x) + 1)
    lo = np.maximum(0, i - window)
    return (c[i] - c[lo]) / (i - lo)


def job_series(run: Run, metric: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(episode, frame, value)`` of one job's metric, NaN rows dropped."""
    if metric == "energy_gap":
        ev = run.evals
        if not ev:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
        ep, fr, v = ev["episode"], ev["frames"], ev["energy_gap"]
    else:
        e = run.episodes
        if not e:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
        ep, fr = e["episode"], e["frames"]
        v = rolling_mean(e["success"], SUCCESS_WINDOW) if metric == "success_rate" else e[metric]
    keep = np.isfinite(v) & np.isfinite(ep) & np.isfinite(fr)
    return ep[keep].astype(np.int64), fr[keep].astype(np.int64), v[keep].astype(np.float64)


def median_band(series: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Median and 25th/75th percentiles over seeds at every episode that at least two seeds reached.

    Each seed's series is held constant between its own points (evaluations are sparse), so the
    statistics at an episode compare the seeds' latest values there."""
    starts = [ep[0] for ep, _ in series if len(ep)]
    ends = [ep[-1] for ep, _ in series if len(ep)]
    if len(starts) < 2:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0)
    # episodes covered by at least two seeds: from the second-smallest start to the second-largest end
    lo, hi = sorted(starts)[1], sorted(ends)[-2]
    grid = np.unique(np.concatenate([ep[(ep >= lo) & (ep <= hi)] for ep, _ in series if len(ep)]))
    stack = np.full((len(series), len(grid)), np.nan)
    for i, (ep, v) in enumerate(series):
        if not len(ep):
            continue
        idx = np.searchsorted(ep, grid, side="right") - 1  # latest point at or before each grid episode
        ok = (idx >= 0) & (grid <= ep[-1])
        stack[i, ok] = v[idx[ok]]
    enough = np.sum(np.isfinite(stack), axis=0) >= 2
    grid, stack = grid[enough], stack[:, enough]
    if not len(grid):  # e.g. two seeds with one evaluation each, at different episodes
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0)
    q25, med, q75 = np.nanpercentile(stack, [25, 50, 75], axis=0)
    return grid, med, q25, q75


def _terrain_title(run: Run) -> str:
    t = run.config.terrain
    return f"{run.summary.get('terrain', 'map')}, start {list(t.start)}, goal {list(t.goal)}"


def _terrain_key(run: Run) -> str:
    return slug(_terrain_title(run).replace("+", " plus ").replace("%", "pct"))


def _label(run: Run) -> str:
    return f"seed {run.seed} (job {run.job})"


def write_sweep_recording(col: Collection, out: Path) -> dict:
    """Write ``out`` (atomically) from ``col``; returns what was logged (entity names, row counts)."""
    groups = col.groups()
    colour = {g: PALETTE[i % len(PALETTE)] for i, g in enumerate(groups)}
    gslug = {g: slug(g) for g in groups}
    if len(set(gslug.values())) < len(gslug):  # distinct labels must stay distinct entities
        gslug = {g: f"{i}_{s}" for i, (g, s) in enumerate(gslug.items())}
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"sweep-{slug(str(col.root))}")
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    logged: dict[str, int] = {}
    terrains: dict[str, tuple[Terrain, Run]] = {}
    for runs in groups.values():
        for run in runs:
            terrains.setdefault(_terrain_key(run), (make_terrain(run.config.terrain), run))
    maps = {key: _terrain_title(run) for key, (_, run) in terrains.items()}
    rec.save(str(tmp), default_blueprint=sweep_blueprint(list(groups), maps))
    try:
        rec.send_recording_name(f"sweep {col.root}")
        for metric in METRICS:
            for g, runs in groups.items():
                per_seed = []
                for run in runs:
                    ep, fr, v = job_series(run, metric)
                    per_seed.append((ep, v))
                    if not len(ep):
                        continue
                    entity = f"{metric}/{gslug[g]}/job_{slug(run.job)}"
                    rec.log(entity, rr.SeriesLines(colors=[colour[g]], widths=1.0, names=f"{g}: {_label(run)}"),
                            static=True)
                    rec.send_columns(entity, indexes=[rr.TimeColumn("episode", sequence=ep),
                                                      rr.TimeColumn("frame", sequence=fr)],
                                     columns=rr.Scalars.columns(scalars=v))
                    logged[entity] = len(ep)
                if len(runs) < 2:
                    continue
                grid, med, q25, q75 = median_band(per_seed)
                if not len(grid):
                    continue
                dark = tuple(int(c * 0.6) for c in colour[g])
                for name, values, width in (("median", med, 3.0), ("q25", q25, 1.5), ("q75", q75, 1.5)):
                    entity = f"{metric}/{gslug[g]}/{name}"
                    rec.log(entity, rr.SeriesLines(colors=[dark], widths=width,
                                                   names=f"{g}: {name} of {len(runs)} seeds"), static=True)
                    rec.send_columns(entity, indexes=[rr.TimeColumn("episode", sequence=grid)],
                                     columns=rr.Scalars.columns(scalars=values))
                    logged[entity] = len(grid)
        for key, (terrain, first) in terrains.items():
            base = f"maps/{key}"
            rec.log(f"{base}/image", rr.Image(pal.level_colours(terrain.levels), draw_order=0.0), static=True)
            rec.log(f"{base}/start", rr.Points2D(cell_centres([terrain.start]), radii=0.45,
                                                 colors=[pal.START_COLOUR], labels=["start"], draw_order=40.0),
                    static=True)
            rec.log(f"{base}/goal", rr.Points2D(cell_centres([terrain.goal]), radii=0.45, colors=[pal.GOAL_COLOUR],
                                                labels=["target"], draw_order=40.0), static=True)
            oracle = (first.summary.get("oracle") or {}).get("min_energy_path")
            if oracle:
                rec.log(f"{base}/oracle", rr.LineStrips2D([cell_centres(oracle)], radii=0.35,
                                                          colors=[pal.ORACLE_COLOUR], labels=["oracle"],
                                                          draw_order=10.0), static=True)
            n = 0
            for g, runs in groups.items():
                for run in runs:
                    if _terrain_key(run) != key:
                        continue
                    path = (run.summary.get("greedy") or {}).get("path") or []
                    if not path:
                        continue
                    # Jobs of one condition share its colour; a small offset per job keeps
                    # identical paths from hiding one another completely.
                    off = 0.08 * ((n % 5) - 2)
                    n += 1
                    entity = f"{base}/greedy/{gslug[g]}/job_{slug(run.job)}"
                    reached = "reached" if run.summary["greedy"].get("reached") else "not reached"
                    rec.log(entity, rr.LineStrips2D([cell_centres(path) + off], radii=0.12, colors=[colour[g]],
                                                    labels=[f"{g}: {_label(run)}, {reached}"], show_labels=False,
                                                    draw_order=20.0), static=True)
                    logged[entity] = 1
    finally:
        rec.disconnect()  # finishes the file (footer)
    os.replace(tmp, out)
    return {"entities": logged, "groups": {g: [r.job for r in runs] for g, runs in groups.items()},
            "maps": list(terrains)}


def colour_key(groups: list[str]) -> str:
    """Which colour is which condition, for the views' titles (the legend would cover the plots)."""
    if len(groups) == 1:
        return ""
    if len(groups) > KEY_MAX:
        return f" ({len(groups)} conditions: hover a line for its name)"
    return " (" + ", ".join(f"{COLOUR_NAMES[i % len(COLOUR_NAMES)]}: {g}" for i, g in enumerate(groups)) + ")"


def sweep_blueprint(groups: list[str], maps: dict[str, str]) -> rrb.Blueprint:
    """Maps on the left, one plot per metric on the right; every plot shows the whole run.

    Legends stay hidden: with a line per seed plus the median band they covered most of each plot.
    The titles say which colour is which condition; thin lines are seeds, dark ones the median
    and quartiles; hovering a line names it."""
    key = colour_key(groups)
    whole = rr.TimeRange(start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.infinite())
    plots = [
        rrb.TimeSeriesView(origin=metric, name=title + key, axis_x=rrb.TimeAxis(view_range=whole),
                           time_ranges=rr.VisibleTimeRange("episode", start=rr.TimeRangeBoundary.infinite(),
                                                           end=rr.TimeRangeBoundary.infinite()),
                           plot_legend=rrb.PlotLegend(visible=False))
        for metric, title in METRICS.items()
    ]
    views = [rrb.Spatial2DView(origin=f"maps/{m}", name=f"final greedy paths: {title}{key}")
             for m, title in maps.items()]
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*views), rrb.Grid(*plots, grid_columns=2), column_shares=[1.0, 1.6]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="episode", play_state="following"),
        collapse_panels=False,
    )


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m analysis.view", description=__doc__.split("\n\n")[0])
    p.add_argument("path", type=Path, help="a sweep directory (multirun/DATE/TIME) or a run directory")
    p.add_argument("--out", type=Path, default=None, help="the .rrd to write (default: PATH/sweep.rrd)")
    return p.parse_args(argv)


@exit_on_error
def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    col = collect(args.path)
    for problem in col.problems:
        print(f"warning: job {problem.job}: {problem.reason}", file=sys.stderr)
    if not col.runs:
        raise HopperError(f"no finished job under {args.path} to show ({len(col.problems)} failed or unfinished)")
    out = args.out or (args.path / "sweep.rrd")
    if out.suffix != ".rrd":
        raise HopperError(f"--out must name a .rrd file, got {out}")
    if not out.parent.is_dir():
        raise HopperError(f"--out: no such directory: {out.parent}")
    info = write_sweep_recording(col, out)
    n_jobs = sum(len(v) for v in info["groups"].values())
    print(f"{n_jobs} job(s) in {len(info['groups'])} condition(s): "
          + "; ".join(f"{g or 'default'} ({len(j)})" for g, j in info["groups"].items()))
    print(f"wrote {out}")
    print(f"open it with:  {Path(sys.executable).parent / 'rerun'} {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
