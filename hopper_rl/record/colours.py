"""The paper's level-map palette (Fig. 9 / Fig. 14): sea level light green, warm above, cool below.

Colour depth grows with ``|level|`` on one scale shared by both signs, so a level of +2 and -2 are
equally deep; the palette only needs numpy, so analysis scripts can reuse it without rerun.
"""

from __future__ import annotations

import numpy as np

SEA_LEVEL = (178, 228, 160)  # light green: level 0
# Gradient stops at |level| / max|level| = 0, 0.5, 1. The first stop is kept light so level +-1 on a
# map with tall relief still reads as "near sea level" rather than as a hazard.
WARM = ((255, 236, 140), (244, 140, 44), (150, 24, 20))  # yellow -> orange -> dark red
COOL = ((184, 222, 246), (72, 140, 210), (20, 36, 130))  # light blue -> blue -> dark blue

START_COLOUR = (20, 20, 20)
GOAL_COLOUR = (230, 0, 180)
ORACLE_COLOUR = (255, 255, 255)
GREEDY_REACHED_COLOUR = (0, 110, 40)
GREEDY_FAILED_COLOUR = (200, 0, 0)
TRAJECTORY_COLOUR = (90, 90, 90)
PERTURBED_COLOUR = (60, 0, 90)

BODY_COLOUR = (170, 165, 155)  # a real body's whole mesh (terrain=body): neutral regolith grey
WINDOW_COLOUR = (255, 215, 0)  # the site window's outline on it

def _ramp(t: np.ndarray, stops: tuple[tuple[int, int, int], ...]) -> np.ndarray:
    """Piecewise-linear colour ramp through ``stops`` for ``t`` in (0, 1]; returns float RGB (N, 3)."""
    stops_arr = np.asarray(stops, dtype=np.float64)
    pos = np.linspace(0.0, 1.0, len(stops_arr))
    return np.stack([np.interp(t, pos, stops_arr[:, c]) for c in range(3)], axis=-1)


def level_colours(levels: np.ndarray) -> np.ndarray:
    """RGB uint8 image ``(H, W, 3)`` of an integer level map in the paper's colours."""
    levels = np.asarray(levels)
    out = np.empty((*levels.shape, 3), dtype=np.float64)
    out[...] = SEA_LEVEL
    scale = max(1, int(np.abs(levels).max(initial=0)))
    # t runs from 1/scale (level +-1) to 1 (the tallest peak or deepest pit).
    t = np.abs(levels) / scale
    up, down = levels > 0, levels < 0
    out[up] = _ramp(t[up], WARM)
    out[down] = _ramp(t[down], COOL)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
