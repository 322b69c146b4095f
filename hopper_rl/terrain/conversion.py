"""§2.1 of the paper: from a surface to a map of integer altitude levels.

Convention (one for the whole project, tested in ``tests/test_terrain.py``)::

    level = ceil(altitude / l) - 1        i.e. the interval (k*l, (k+1)*l]  ->  level k

so ``(0, l]`` is level 0 (the paper's "first positive level"), ``(-l, 0]`` is level -1 (its
"first negative level"), and an altitude exactly on a boundary ``k*l`` takes the lower level
``k - 1``, as the paper asks of a cell centre that lies on a contour. The paper writes the
positive intervals as ``[0, l)``, ``[l, 2l)``; that disagrees with ``(-l, 0]`` at 0 and with the
lower-level rule at every boundary, so we keep the rule and the paper's negative intervals.
Altitudes within ``BOUNDARY_TOL * l`` of a boundary count as on it, so ``0.3 / 0.1`` lands on the
boundary despite floating point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hopper_rl.errors import HopperError

BOUNDARY_TOL = 1e-9


def altitude_to_levels(altitude: np.ndarray, l: float) -> np.ndarray:  # noqa: E741
    """Integer levels of an altitude grid for a bouncing height ``l`` (> 0)."""
    if not l > 0:
        raise HopperError(f"bouncing height l must be positive, got {l}")
    altitude = np.asarray(altitude, dtype=np.float64)
    if not np.all(np.isfinite(altitude)):
        raise HopperError("altitude grid holds NaN or infinite values")
    q = altitude / l
    nearest = np.rint(q)
    on_boundary = np.abs(q - nearest) <= BOUNDARY_TOL
    levels = np.where(on_boundary, nearest, np.ceil(q)) - 1
    return levels.astype(np.int64)


@dataclass(frozen=True)
class SeaLevel:
    """The quantities of §2.1 for one surface region."""

    d_near: float  # d_n: shortest distance from the region to the centre of mass
    d_far: float  # d_f: longest distance
    l: float  # rover's maximum bouncing height  # noqa: E741

    @property
    def radius(self) -> float:
        """Radius of the sphere that is the local sea level, (d_n + d_f) / 2."""
        return 0.5 * (self.d_near + self.d_far)

    @property
    def max_difference(self) -> float:
        """L ~ d_f - d_n, the largest altitude difference in the region."""
        return self.d_far - self.d_near

    @property
    def num_intervals(self) -> float:
        """N = L / l, how many level intervals the altitude range spans."""
        return self.max_difference / self.l


def sea_level(distances: np.ndarray, l: float) -> SeaLevel:  # noqa: E741
    """§2.1's sea level of a region given the distances of its points to the centre of mass."""
    distances = np.asarray(distances, dtype=np.float64)
    if distances.size == 0 or not np.all(np.isfinite(distances)):
        raise HopperError("distances must be a non-empty array of finite numbers")
    return SeaLevel(float(distances.min()), float(distances.max()), float(l))


def distances_to_levels(distances: np.ndarray, l: float) -> tuple[np.ndarray, SeaLevel]:  # noqa: E741
    """Levels of cells given each cell centre's distance to the body's centre of mass."""
    sl = sea_level(distances, l)
    altitude = np.asarray(distances, dtype=np.float64) - sl.radius
    return altitude_to_levels(altitude, l), sl
