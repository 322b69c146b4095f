"""Seeded, reproducible stand-ins for the paper's maps (they were never published).

- :func:`discrete`: a plateau map like Fig. 9 (axis-aligned plateaus stacked on sea level).
- :func:`discrete_paper`: a plateau map with Fig. 9's character: plateaus *and* basins, so plenty
  of cells lie below sea level, cliffs (hazards) along the way, and a min-energy route through the
  interior with a walk/roll/hop mix.
- :func:`surface_a`, :func:`surface_b`: smooth hypothetical 3-D surfaces like Fig. 14, written as
  the distance of each cell centre to the body's centre of mass and converted by §2.1
  (:func:`~hopper_rl.terrain.conversion.distances_to_levels`).

All take any ``height`` x ``width``; the surfaces are defined on the unit square, so a bigger grid
samples the same surface more finely. :func:`perturb` is §4.2.2's ±1-level perturbation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hopper_rl.errors import HopperError
from hopper_rl.terrain.conversion import distances_to_levels
from hopper_rl.terrain.level_map import Cell, Terrain

BODY_RADIUS = 50.0  # a ~100 m asteroid, in metres


def _check_size(height: int, width: int) -> None:
    if height < 1 or width < 1 or height * width < 2:
        raise HopperError(f"map must have at least 2 cells, got {width} x {height}")


def discrete(
    height: int = 30,
    width: int = 30,
    start: Sequence[int] = (2, 27),
    goal: Sequence[int] = (26, 3),
    seed: int = 9,
    plateaus: int = 14,
) -> Terrain:
    """Plateaus: ``plateaus`` random rectangles, each raising or lowering its cells by one level.

    Where rectangles overlap the steps add up, so cliffs of two or more levels (hazards) appear at
    some plateau edges, as on Fig. 9.
    """
    _check_size(height, width)
    rng = np.random.default_rng(seed)
    levels = np.zeros((height, width), dtype=np.int64)
    for _ in range(plateaus):
        h = int(rng.integers(max(1, height // 8), max(2, height // 2) + 1))
        w = int(rng.integers(max(1, width // 8), max(2, width // 2) + 1))
        y0 = int(rng.integers(0, max(1, height - h + 1)))
        x0 = int(rng.integers(0, max(1, width - w + 1)))
        levels[y0 : y0 + h, x0 : x0 + w] += int(rng.choice([-1, 1, 1]))
    return Terrain(levels, tuple(start), tuple(goal), name="discrete")


def discrete_paper(
    height: int = 30,
    width: int = 30,
    start: Sequence[int] = (2, 27),
    goal: Sequence[int] = (26, 3),
    seed: int = 55,
    rectangles: int = 45,
    min_side: int = 4,
    max_side: int = 10,
    down: float = 0.5,
) -> Terrain:
    """``rectangles`` random rectangles, each lowering (probability ``down``) or raising its cells
    by one level; overlaps add up, so two-level steps (hazards) appear at the edges of stacked
    ones. Sides are drawn uniformly in ``min_side..max_side`` cells; a rectangle's corner may lie
    off the map (it is clipped), so the map's edge is as rugged as its interior (``discrete``
    keeps rectangles inside, which leaves a flat rim an optimum can walk along).

    Defaults (``conf/terrain/discrete_paper.yaml``): seed 55 was picked among seeds 0-59 of these
    parameters as one whose map has, from the paper's start [2, 27] to its target [26, 3], a
    min-energy route of 48 steps (the paper's Fig. 10 length: the Manhattan distance) with at least
    two walks, rolls and hops, no cell on the map's edge, at least five cells beside a hazard, at
    least a quarter of the cells below sea level, and a γ = 0.9 discounted optimum that reaches
    the target (``tests/test_discrete_paper.py`` checks these from the map and the oracle).
    """
    _check_size(height, width)
    if not (1 <= min_side <= max_side):
        raise HopperError(f"need 1 <= min_side <= max_side, got {min_side}, {max_side}")
    if not 0.0 <= down <= 1.0:
        raise HopperError(f"down must be a probability in [0, 1], got {down}")
    rng = np.random.default_rng(seed)
    levels = np.zeros((height, width), dtype=np.int64)
    for _ in range(rectangles):
        h = int(rng.integers(min_side, max_side + 1))
        w = int(rng.integers(min_side, max_side + 1))
        y0 = int(rng.integers(-h + 1, height))
        x0 = int(rng.integers(-w + 1, width))
        step = -1 if rng.random() < down else 1
        levels[max(0, y0) : y0 + h, max(0, x0) : x0 + w] += step
    return Terrain(levels, tuple(start), tuple(goal), name="discrete_paper")


def _unit_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centre coordinates (u, v) in [0, 1]: u along x (columns), v along y (rows)."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    return np.meshgrid(u, v)


def _bump(u: np.ndarray, v: np.ndarray, cu: float, cv: float, amp: float, sigma: float):
    return amp * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2.0 * sigma**2))


def _surface(height: int, width: int, bumps, waves, l: float, scale: float):  # noqa: E741
    _check_size(height, width)
    u, v = _unit_grid(height, width)
    relief = sum(_bump(u, v, *b) for b in bumps)
    relief = relief + sum(a * np.sin(2 * np.pi * (fu * u + fv * v) + p) for a, fu, fv, p in waves)
    distances = BODY_RADIUS + scale * relief
    levels, _ = distances_to_levels(distances, l)
    return levels, distances - distances.mean()


def surface_a(
    height: int = 30,
    width: int = 30,
    start: Sequence[int] = (1, 1),
    goal: Sequence[int] = (25, 27),
    l: float = 0.3,  # noqa: E741
    scale: float = 1.0,
) -> Terrain:
    """Hypothetical surface A (Fig. 14 left): two hills, a crater and a gentle swell."""
    bumps = [
        (0.35, 0.35, 3.0, 0.10),  # hill between start and goal
        (0.75, 0.55, 2.5, 0.08),  # second hill
        (0.55, 0.80, -2.5, 0.07),  # crater near the goal
        (0.15, 0.75, 1.5, 0.12),
    ]
    waves = [(0.3, 1.0, 0.5, 0.3), (0.2, 0.5, 1.5, 1.1)]
    levels, alt = _surface(height, width, bumps, waves, l, scale)
    return Terrain(levels, tuple(start), tuple(goal), name="A", altitude=alt)


def surface_b(
    height: int = 30,
    width: int = 30,
    start: Sequence[int] = (4, 27),
    goal: Sequence[int] = (23, 3),
    l: float = 0.3,  # noqa: E741
    scale: float = 1.0,
) -> Terrain:
    """Hypothetical surface B (Fig. 14 right): a ridge across the diagonal and two basins."""
    bumps = [
        (0.50, 0.50, 3.0, 0.09),  # central peak on the straight route
        (0.30, 0.30, -2.0, 0.10),  # basin
        (0.70, 0.75, -2.0, 0.09),  # basin
        (0.80, 0.20, 1.5, 0.07),  # knoll beside the target
        (0.20, 0.65, 2.0, 0.06),
    ]
    waves = [(0.4, 0.7, -0.7, 0.0), (0.25, 1.5, 1.0, 2.0)]
    levels, alt = _surface(height, width, bumps, waves, l, scale)
    return Terrain(levels, tuple(start), tuple(goal), name="B", altitude=alt)


def perturb(terrain: Terrain, percent: float, seed: int = 0) -> Terrain:
    """§4.2.2: change ``round(percent% of cells)`` cells by ±1 level (start and goal excluded).

    The same ``(map, percent, seed)`` always picks the same cells and signs; the cells changed are
    returned in ``Terrain.perturbed`` (sorted by flat index).
    """
    if not 0 <= percent <= 100:
        raise HopperError(f"perturbation percent must be in [0, 100], got {percent}")
    n_cells = terrain.height * terrain.width
    count = int(round(percent / 100.0 * n_cells))
    candidates = np.array(  # int64 even when empty (a 2-cell map): it indexes the levels
        [i for i in range(n_cells) if i not in (terrain.index(terrain.start), terrain.index(terrain.goal))],
        dtype=np.int64,
    )
    if count > len(candidates):
        raise HopperError(f"cannot perturb {count} cells of a map with {len(candidates)} free cells")
    rng = np.random.default_rng(seed)
    chosen = np.sort(rng.choice(candidates, size=count, replace=False))
    signs = rng.choice([-1, 1], size=count)
    levels = terrain.levels.copy()
    flat = levels.reshape(-1)
    flat[chosen] += signs
    cells: tuple[Cell, ...] = tuple(terrain.cell(i) for i in chosen)
    return Terrain(
        levels,
        terrain.start,
        terrain.goal,
        name=f"{terrain.name}+{percent:g}%",
        altitude=terrain.altitude,
        perturbed=cells,
        cost_scale=terrain.cost_scale,
        site=terrain.site,
    )
