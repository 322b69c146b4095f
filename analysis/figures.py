"""The paper's figures (Figs. 9-21) from run logs, plus the greedy path's energy gap to the oracle.

Every figure takes the runs of one condition (one or several seeds). Curves over seeds show each
seed thin and their median bold, with the interquartile range and the min-max range shaded where
there are two or more (:func:`seed_statistics`).
Colours are the Rerun recordings' (``hopper_rl.record.colours``), so a figure and a recording of
the same run look alike.
"""

from __future__ import annotations

import textwrap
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


def rgb(c: tuple[int, int, int]) -> tuple[float, float, float]:
    return (c[0] / 255, c[1] / 255, c[2] / 255)


def terrain_of(run: Run) -> Terrain:
    """The run's terrain, rebuilt from its composed config (same generator, seed and perturbation)."""
    return make_terrain(run.config.terrain)


def _title(ax: plt.Axes, title: str, width: int = 100) -> None:
    # a condition is its overrides, which can run to hundreds of characters (a search trial's):
    # wrapped, so that the figure is as wide as its axes, not as its title
    ax.set_title("\n".join(textwrap.fill(line, width) for line in title.splitlines()), fontsize=9)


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
    _title(ax, title)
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
    _title(ax, title)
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
    _title(ax, title)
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


def rolling_median(y: np.ndarray, window: int) -> np.ndarray:
    """The median of each episode's last ``window`` values (fewer at the start: no lag, no gap). Why
    a median: steps per episode are bimodal here (an episode reaches the target in ~50 steps or runs to
    the 1000-step cap), and a running mean of that is a level no episode has; the rolling median drops
    only once most episodes of the window succeed."""
    y = np.asarray(y, dtype=float)
    if window <= 1 or len(y) < 2:
        return y.copy()
    head = np.array([np.median(y[: i + 1]) for i in range(min(window - 1, len(y)))])
    if len(y) < window:
        return head
    body = np.median(np.lib.stride_tricks.sliding_window_view(y, window), axis=1)
    return np.concatenate([head, body])


def rolling_window(n_episodes: int) -> int:
    """Episodes per rolling median: 25, or 1 % of the longest run once that is more (long runs)."""
    return max(25, n_episodes // 100)


SMALL_MULTIPLES = 10  # seeds drawn one panel each; beyond that the panels would be unreadable


def fig_episode_metric(runs: list[Run], column: str, ylabel: str, path: Path, title: str,
                       reading: str | None = None, optimum: float | None = None) -> Path:
    """Figs. 11-12, 19, 20 (steps per episode) and Figs. 13, 18 (accumulated Qtarget per episode).

    Top left: each seed's rolling median (thin, one colour per seed) under the median across seeds of
    those rolling medians (bold) and their interquartile band, with the min-energy path's steps
    dashed; top right: what the paper's figure shows (``reading``) beside what this figure shows; below:
    one small panel per seed (its raw values as dots, its rolling median as a line, its first success
    marked), so a seed is read on its own and not lost in the band."""
    series = [np.asarray(r.episodes.get(column, np.array([])), dtype=float) for r in runs]
    successes = [np.asarray(r.episodes.get("success", np.array([]))) for r in runs]
    n = max((len(s) for s in series), default=0)
    window = rolling_window(n)
    rolled = [rolling_median(s, window) for s in series]
    shown = list(range(min(len(runs), SMALL_MULTIPLES)))
    cols = min(5, max(1, len(shown)))
    rows_small = -(-len(shown) // cols) if shown else 0
    fig = plt.figure(figsize=(12.4, 3.8 + 1.7 * rows_small))
    grid = fig.add_gridspec(1 + rows_small, cols, height_ratios=[2.2] + [1.0] * rows_small, hspace=0.55,
                            wspace=0.25)
    ax = fig.add_subplot(grid[0, : max(1, cols - 2)] if cols > 2 else grid[0, 0])
    colours = plt.get_cmap("tab10").colors
    for i, r in enumerate(rolled):
        if len(r):
            ax.plot(np.arange(1, len(r) + 1), r, color=colours[i % 10], lw=0.8, alpha=0.8,
                    label=f"seed {runs[i].seed}" if len(runs) <= SMALL_MULTIPLES else None)
    present = [r for r in rolled if len(r)]
    if len(present) > 1:
        st = seed_statistics(present, 1)
        # across seeds only where at least half of them ran that long: a median of the one or two
        # longest seeds is not a statement about the seeds
        keep = st["count"] >= max(2, (len(present) + 1) // 2)
        x = st["episode"][keep]
        ax.fill_between(x, st["q25"][keep], st["q75"][keep], color="0.5", alpha=0.25, lw=0,
                        label="interquartile range over seeds")
        ax.plot(x, st["median"][keep], color="k", lw=2.0, label="median over seeds (while half of them run)")
    if optimum is not None:
        ax.axhline(optimum, color=rgb(C.GOAL_COLOUR), lw=1.0, ls="--", label=f"min-energy path: {optimum:g} steps")
    ax.set_xlabel("episode")
    ax.set_ylabel(f"{ylabel}\n(rolling median of {window} episodes)")
    _title(ax, title)
    if not n:
        ax.text(0.5, 0.5, "no finished episodes", transform=ax.transAxes, ha="center")
    tax = fig.add_subplot(grid[0, cols - 2:] if cols > 2 else grid[0, -1])
    tax.axis("off")
    if n:  # beside the curves, not over them
        tax.legend(*ax.get_legend_handles_labels(), fontsize=6.5, ncols=2, loc="lower left", frameon=False)
    here = _here_text(rolled, successes, optimum)
    tax.text(0.0, 1.0, "Paper: " + (reading or "no figure of this kind") + "\n\nHere: " + here,
             transform=tax.transAxes, va="top", ha="left", fontsize=7.5, wrap=True)
    ylim = (min((float(np.nanmin(s)) for s in series if len(s)), default=0.0),
            max((float(np.nanmax(s)) for s in series if len(s)), default=1.0))
    for k, i in enumerate(shown):
        sax = fig.add_subplot(grid[1 + k // cols, k % cols])
        s, r = series[i], rolled[i]
        if len(s):
            xs = np.arange(1, len(s) + 1)
            sax.plot(xs, s, ".", ms=1.2, color="0.6")
            sax.plot(xs, r, color=colours[i % 10], lw=1.2)
            hit = np.flatnonzero(successes[i] > 0) if len(successes[i]) else []
            if len(hit):
                sax.axvline(hit[0] + 1, color=rgb(C.GREEDY_REACHED_COLOUR), lw=0.8, ls=":")
        if optimum is not None:
            sax.axhline(optimum, color=rgb(C.GOAL_COLOUR), lw=0.6, ls="--")
        sax.set_ylim(ylim[0] - 0.03 * (ylim[1] - ylim[0]), ylim[1] + 0.03 * (ylim[1] - ylim[0]))
        sax.set_title(f"seed {runs[i].seed}" + ("" if len(s) else ": no episodes"), fontsize=7)
        if k // cols == rows_small - 1:
            sax.set_xlabel("episode", fontsize=7)
        sax.tick_params(labelsize=6)
    if len(runs) > len(shown):
        fig.text(0.5, 0.01, f"panels: the first {len(shown)} of {len(runs)} seeds", ha="center", fontsize=7)
    return _save(fig, path)


def _here_text(rolled: list[np.ndarray], successes: list[np.ndarray], optimum: float | None) -> str:
    """What this figure shows, in the terms of the paper's reading: episodes run, first successes,
    and where each seed's rolling median ends."""
    ends = [float(r[-1]) for r in rolled if len(r)]
    if not ends:
        return "no finished episodes."
    lengths = [len(r) for r in rolled if len(r)]
    first = sum(bool(len(s) and np.any(s > 0)) for s in successes)
    text = (f"{len(ends)} seed(s), {min(lengths):,}–{max(lengths):,} episodes; a successful episode (dotted line) "
            f"in {first} of {len(rolled)}; the rolling median ends at {min(ends):,.0f}–{max(ends):,.0f}")
    if optimum is not None:
        near = sum(e <= 1.5 * optimum for e in ends)
        text += f", within 1.5 × the min-energy path's {optimum:g} steps in {near} of {len(ends)} seeds"
    return text + "."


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
    _title(ax, title)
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
