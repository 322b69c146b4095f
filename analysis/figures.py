"""The paper's figures (Figs. 9-21) from run logs, plus the greedy path's energy gap to the oracle.

Every figure takes the runs of one condition (one or several seeds). Curves over seeds show each
seed thin and their median bold, with the interquartile range and the min-max range shaded where
there are two or more (:func:`seed_statistics`).
Colours are the Rerun recordings' (``hopper_rl.record.colours``), so a figure and a recording of
the same run look alike.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never a display (CI, ssh, sweeps on a cluster)
import matplotlib.patheffects as pe  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from analysis.load import Run  # noqa: E402
from hopper_rl.record import colours as C  # noqa: E402
from hopper_rl.terrain import Terrain, make_terrain  # noqa: E402

DPI = 90  # keeps each PNG well under 300 KB (and a results folder of 7 experiments under ~5 MB)
FIRST_EPISODES = 400  # the magnified window of Fig. 12


def rgb(c: tuple[int, int, int]) -> tuple[float, float, float]:
    return (c[0] / 255, c[1] / 255, c[2] / 255)


def terrain_of(run: Run) -> Terrain:
    """The run's terrain, rebuilt from its composed config (same generator, seed and perturbation)."""
    return make_terrain(run.config.terrain)


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _level_axes(ax: plt.Axes, terrain: Terrain) -> None:
    """The level map in the paper's palette, row 0 on top, with start, target and perturbed cells."""
    ax.imshow(C.level_colours(terrain.levels), interpolation="nearest")
    h, w = terrain.levels.shape
    ax.set_xticks(range(0, w, 5))
    ax.set_yticks(range(0, h, 5))
    ax.set_xlabel("x (column)")
    ax.set_ylabel("y (row)")
    if terrain.perturbed:
        px, py = zip(*terrain.perturbed, strict=True)
        ax.scatter(px, py, marker="*", s=70, facecolors="none", edgecolors=rgb(C.PERTURBED_COLOUR), linewidths=1.0,
                   label=f"perturbed ({len(terrain.perturbed)} cells)", zorder=4)
    ax.scatter(*terrain.start, marker="o", s=60, color=rgb(C.START_COLOUR), label="start", zorder=5)
    ax.scatter(*terrain.goal, marker="X", s=80, color=rgb(C.GOAL_COLOUR), label="target", zorder=5)


def _swatch_colour(levels: np.ndarray, lv: int) -> np.ndarray:
    # level_colours scales by the map's own max |level|: colour each swatch on that same scale
    ref = np.array([[lv, int(np.abs(levels).max())]])
    return C.level_colours(ref)[0, 0] / 255


def fig_levels(terrain: Terrain, path: Path, title: str) -> Path:
    """Figs. 9 / 15: the level map."""
    fig, ax = plt.subplots(figsize=(6.4, 5))
    _level_axes(ax, terrain)
    levels = np.unique(terrain.levels)
    swatches = [Patch(color=_swatch_colour(terrain.levels, int(lv)), label=f"level {int(lv)}") for lv in levels]
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + swatches, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, frameon=False)
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def fig_terrain3d(terrain: Terrain, path: Path, title: str) -> Path:
    """Fig. 14: the surface in 3-D, coloured by level (heights: the altitude, or the levels for a
    map that never had one, like the discrete plateaus)."""
    z = terrain.altitude if terrain.altitude is not None else terrain.levels.astype(float)
    h, w = z.shape
    x, y = np.meshgrid(np.arange(w), np.arange(h))
    fig = plt.figure(figsize=(6.4, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(x, y, z, facecolors=C.level_colours(terrain.levels) / 255, rstride=1, cstride=1, linewidth=0,
                    antialiased=False, shade=False)
    for cell, colour, mark in ((terrain.start, C.START_COLOUR, "o"), (terrain.goal, C.GOAL_COLOUR, "X")):
        ax.scatter([cell[0]], [cell[1]], [z[cell[1], cell[0]] + 0.2], color=rgb(colour), marker=mark, s=50)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("altitude" if terrain.altitude is not None else "level")
    ax.invert_yaxis()  # row 0 at the back, as on the level map
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def fig_paths(terrain: Terrain, runs: list[Run], path: Path, title: str) -> Path:
    """Figs. 10, 16, 17, 21: the oracle's min-energy path and each seed's final greedy path."""
    fig, ax = plt.subplots(figsize=(6.4, 5))
    _level_axes(ax, terrain)
    oracle = np.asarray(runs[0].summary["oracle"].get("min_energy_path") or [])
    if len(oracle):
        ax.plot(oracle[:, 0], oracle[:, 1], color="white", lw=4.0, zorder=2,
                path_effects=[pe.Stroke(linewidth=5.5, foreground="0.3"), pe.Normal()],
                label=f"oracle min energy ({runs[0].summary['oracle']['min_energy']:g}, "
                      f"{runs[0].summary['oracle']['min_energy_steps']} steps)")
    for i, run in enumerate(runs):
        g = run.summary["greedy"]
        p = np.asarray(g["path"])
        colour = rgb(C.GREEDY_REACHED_COLOUR if g["reached"] else C.GREEDY_FAILED_COLOUR)
        jitter = 0.12 * (i - (len(runs) - 1) / 2)  # seeds side by side rather than on top of each other
        energy = "—" if g.get("energy") is None else f"{g['energy']:g}"
        ax.plot(p[:, 0] + jitter, p[:, 1] + jitter, color=colour, lw=1.4, zorder=3,
                ls=["-", "--", ":", "-."][i % 4],
                label=f"seed {run.seed}: {'reaches' if g['reached'] else 'fails'}, energy {energy}, "
                      f"{g['steps']} steps")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, frameon=False)
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or len(y) < window:
        return y
    kernel = np.ones(window) / window
    head = np.cumsum(y[: window - 1]) / np.arange(1, window)  # a growing window at the start: no lag, no gap
    return np.concatenate([head, np.convolve(y, kernel, mode="valid")])


def seed_statistics(series: list[np.ndarray], window: int) -> dict[str, np.ndarray]:
    """Per episode 1..n, across seeds (each seed's running mean of ``window`` first): the median,
    the quartiles (25 %, 75 %), min and max, and how many seeds reached that episode (seeds of
    unequal length: the statistics at an episode use the seeds that reached it)."""
    smoothed = [_smooth(np.asarray(s, dtype=float), window) for s in series if len(s)]
    n = max((len(s) for s in smoothed), default=0)
    stack = np.full((len(smoothed), n), np.nan)
    for i, s in enumerate(smoothed):
        stack[i, : len(s)] = s
    if not n:
        empty = np.array([])
        return {"episode": empty, "median": empty, "q25": empty, "q75": empty, "min": empty, "max": empty,
                "count": empty.astype(int), "smoothed": smoothed}
    q25, median, q75 = np.nanpercentile(stack, [25, 50, 75], axis=0)
    return {"episode": np.arange(1, n + 1), "median": median, "q25": q25, "q75": q75,
            "min": np.nanmin(stack, axis=0), "max": np.nanmax(stack, axis=0),
            "count": np.sum(~np.isnan(stack), axis=0), "smoothed": smoothed}


def _seed_band(ax: plt.Axes, series: list[np.ndarray], label: str, colour: str, window: int,
               limit: int | None = None) -> dict[str, np.ndarray] | None:
    """Each seed thin, the median across seeds bold, the interquartile range shaded and the
    min-max range shaded lighter (:func:`seed_statistics`). Why the median: a seed whose episodes
    run to the step cap (1000) beside seeds at the optimum's ~50 drags a mean to the middle, where
    no seed is."""
    if limit is not None:
        series = [s[:limit] for s in series]
    series = [s for s in series if len(s)]
    if not series:
        return None
    st = seed_statistics(series, window)
    for s in st["smoothed"] if len(series) > 1 else []:
        ax.plot(np.arange(1, len(s) + 1), s, color=colour, lw=0.5, alpha=0.35)
    x = st["episode"]
    ax.plot(x, st["median"], color=colour, lw=1.3, label=label)
    if len(series) > 1:
        ax.fill_between(x, st["min"], st["max"], color=colour, alpha=0.08, lw=0, label="min-max over seeds")
        ax.fill_between(x, st["q25"], st["q75"], color=colour, alpha=0.25, lw=0, label="interquartile range")
    return st


def fig_episode_metric(runs: list[Run], column: str, ylabel: str, path: Path, title: str,
                       magnify: bool = True) -> Path:
    """Figs. 11 + 12 (steps per episode, with the first 400 episodes magnified) and Figs. 13, 18
    (accumulated Qtarget per episode)."""
    series = [r.episodes.get(column, np.array([])) for r in runs]
    n = max((len(s) for s in series), default=0)
    window = max(1, n // 200)  # ~200 points across the full run: readable with tens of thousands of episodes
    ncols = 2 if magnify else 1
    fig, axes = plt.subplots(1, ncols, figsize=(6.2 * ncols, 3.6), squeeze=False)
    seeds = ",".join(str(r.seed) for r in runs)
    label = f"median over seeds {seeds}" if len(runs) > 1 else f"seed {seeds}"
    ax = axes[0, 0]
    _seed_band(ax, series, label + (f" (running mean of {window})" if window > 1 else ""), "tab:blue", window)
    ax.set_xlabel("episode")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    if n:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no finished episodes", transform=ax.transAxes, ha="center")
    if magnify:
        ax2 = axes[0, 1]
        _seed_band(ax2, series, label, "tab:blue", 1, limit=FIRST_EPISODES)
        shown = min(FIRST_EPISODES, max(n, 1))  # a short run: its whole length, not an empty axis
        ax2.set_xlim(0, shown + 1)
        ax2.set_xlabel("episode")
        ax2.set_ylabel(ylabel)
        ax2.set_title(f"first {shown} episodes (unsmoothed)"
                      + ("" if n > FIRST_EPISODES else f"; the run had only {n}"), fontsize=9)
    return _save(fig, path)


def fig_energy_gap(runs: list[Run], path: Path, title: str) -> Path:
    """Not in the paper: the greedy path's energy above the oracle's minimum at each evaluation
    (0 = a min-energy path), and which evaluations' greedy paths did not reach the goal at all."""
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7, 4.8), sharex=True, height_ratios=[3, 1])
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    any_gap = False
    for i, run in enumerate(runs):
        ev = run.evals
        if not ev:
            continue
        frames, gap, reached = ev["frames"], ev["energy_gap"], ev["reached"] > 0
        colour = colours[i % len(colours)]
        ok = reached & ~np.isnan(gap)
        any_gap |= bool(ok.any())
        ax.plot(frames[ok], gap[ok], "o-", ms=2.5, lw=1.0, color=colour, label=f"seed {run.seed}")
        ax2.plot(frames, reached.astype(float) + 0.03 * i, ".", ms=3, color=colour)
    ax.axhline(0.0, color="k", lw=0.8, ls="--")
    ax.set_ylabel("energy gap to oracle")
    ax.set_yscale("symlog", linthresh=0.05)
    ax.set_title(title, fontsize=9)
    if any_gap:
        ax.legend(fontsize=7, ncols=min(len(runs), 5))
    else:
        ax.text(0.5, 0.5, "the greedy path never reached the goal", transform=ax.transAxes, ha="center",
                color=rgb(C.GREEDY_FAILED_COLOUR))
    ax2.set_yticks([0, 1], ["fails", "reaches"])
    ax2.set_ylim(-0.3, 1.3 + 0.03 * len(runs))
    ax2.set_xlabel("frames")
    ax2.set_ylabel("greedy path")
    return _save(fig, path)
