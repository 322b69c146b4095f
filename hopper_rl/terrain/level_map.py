"""The level map every other layer works on: integer altitude levels on an H x W grid.

Positions are ``(x, y)`` cells: ``x`` is the column, ``y`` the row (row 0 printed on top). The
paper quotes cell centres, so its ``[2.5, 27.5]`` is cell ``(2, 27)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hopper_rl.errors import HopperError

Cell = tuple[int, int]


@dataclass(frozen=True)
class Terrain:
    """A level map with a start and a goal cell.

    ``altitude`` (same shape, metres or dimensionless) is kept when the map came from a surface,
    for 3-D views; ``perturbed`` lists the cells a perturbation changed (§4.2.2).
    """

    levels: np.ndarray
    start: Cell
    goal: Cell
    name: str = "terrain"
    altitude: np.ndarray | None = None
    perturbed: tuple[Cell, ...] = field(default_factory=tuple)
    # Optional energy model (terrain=body terrain.gravity=true): a positive factor per cell, the
    # local surface gravity relative to the body's mean; a move's walk/roll/hop cost is scaled by
    # the mean of its two cells' factors (``hopper_rl.env.rules.move_cost_scale``). None: the
    # paper's constant costs, bit for bit.
    cost_scale: np.ndarray | None = None
    site: object | None = None  # where the map lies on a real body (hopper_rl.terrain.body.Site)

    def __post_init__(self) -> None:
        levels = np.asarray(self.levels)
        if levels.ndim != 2 or levels.size == 0:
            raise HopperError(f"level map must be a non-empty 2-D grid, got shape {levels.shape}")
        if not np.issubdtype(levels.dtype, np.integer):
            raise HopperError(f"level map must hold integers, got dtype {levels.dtype}")
        object.__setattr__(self, "levels", levels.astype(np.int64, copy=False))
        object.__setattr__(self, "start", self._cell(self.start, "start"))
        object.__setattr__(self, "goal", self._cell(self.goal, "goal"))
        if self.start == self.goal:
            raise HopperError(f"start and goal are the same cell {list(self.start)}")
        object.__setattr__(self, "perturbed", tuple(tuple(map(int, c)) for c in self.perturbed))
        if self.cost_scale is not None:
            scale = np.asarray(self.cost_scale, dtype=np.float64)
            if scale.shape != levels.shape or not np.all(np.isfinite(scale)) or not np.all(scale > 0):
                raise HopperError("cost_scale must be a positive finite grid of the level map's shape")
            object.__setattr__(self, "cost_scale", scale)

    def _cell(self, cell: object, what: str) -> Cell:
        try:
            x, y = (int(v) for v in cell)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            raise HopperError(f"{what} must be a cell [x, y], got {cell!r}") from None
        h, w = self.levels.shape
        if not (0 <= x < w and 0 <= y < h):
            raise HopperError(
                f"{what} [{x}, {y}] is off the {w} x {h} map (x in 0..{w - 1}, y in 0..{h - 1})"
            )
        return (x, y)

    @property
    def height(self) -> int:
        return int(self.levels.shape[0])

    @property
    def width(self) -> int:
        return int(self.levels.shape[1])

    def level(self, cell: Cell) -> int:
        x, y = cell
        return int(self.levels[y, x])

    def index(self, cell: Cell) -> int:
        """Flat state index ``y * W + x``."""
        x, y = cell
        return y * self.width + x

    def cell(self, index: int) -> Cell:
        return (int(index) % self.width, int(index) // self.width)
