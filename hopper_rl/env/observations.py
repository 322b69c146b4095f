"""What the agent sees of a cell, selectable by ``env.observation``.

Every encoding is a fixed table ``(H * W, D)`` computed once, so observing a batch of rovers is one
gather. Encodings:

- ``vertices`` (the paper, §3.2): the four corner coordinates of the current cell,
  ``(x, y), (x+1, y), (x, y+1), (x+1, y+1)``, each scaled to ``[-1, 1]`` by the map size: 8 numbers.
  (They carry no more than the cell's position; the paper's choice, kept for fidelity.)
- ``rectangle``: the cell's canvas rectangle by two corners, ``(x, y), (x+1, y+1)``, scaled like
  ``vertices``: 4 numbers (the public DQN maze tutorial whose hyper-parameter names Table 2 uses
  draws its rover as such a rectangle, but does not feed it to its network; a reading of "the four
  vertex coordinates").
- ``relative``: the position relative to the target, ``((x - gx) / W, (y - gy) / H)``: 2 numbers
  (that tutorial's network input, ``(agent - target) / canvas``; zero at the target; settled from
  its code in ``experiments/screens/tutorial.md``).
- ``onehot``: the cell as a one-hot vector of length ``H * W`` (a tabular agent in network form).
- ``index``: the flat cell index ``y * W + x`` as one number, for a Q table (``agent.table``);
  one float per frame in the replay memory instead of ``H * W`` for ``onehot``.
- ``patch``: the level differences to the ``(2r+1)^2`` cells around the rover, clipped to
  ``[-2, 2]`` and halved (a difference of 2 is already a hazard; off-map cells read as 2), plus the
  rover's position and the offset to the goal, both scaled by the map size. Depends only on local
  shape and the goal direction, so a policy trained on one map can be run on another.
- ``map``: the whole level map as an image ``(4, H + 2, W + 2)`` with a one-cell border that is
  off the map: channel 0 the level relative to the rover's level (0 off the map), channel 1 the
  off-map mask, channel 2 the rover's cell, channel 3 the target's cell (one-hot). It carries the
  terrain, so a planner network (``hopper_rl.agents.planner``) can plan on a map it never saw, of
  any size. The table holds one image per cell (``S * 4 * (H+2) * (W+2)`` floats: 45 MB at
  40 x 40); :func:`map_observation` builds one image for one cell.
"""

from __future__ import annotations

import numpy as np

from hopper_rl.errors import HopperError
from hopper_rl.terrain import Terrain

OBSERVATIONS = ("vertices", "onehot", "patch", "index", "map", "rectangle", "relative")
MAP_CHANNELS = ("level", "off_map", "rover", "target")


def _vertices(terrain: Terrain) -> np.ndarray:
    h, w = terrain.levels.shape
    ys, xs = np.divmod(np.arange(h * w), w)
    corners = []
    for cx, cy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        corners += [2.0 * (xs + cx) / w - 1.0, 2.0 * (ys + cy) / h - 1.0]
    return np.stack(corners, axis=1)


def _rectangle(terrain: Terrain) -> np.ndarray:
    h, w = terrain.levels.shape
    ys, xs = np.divmod(np.arange(h * w), w)
    return np.stack([2.0 * xs / w - 1.0, 2.0 * ys / h - 1.0, 2.0 * (xs + 1) / w - 1.0, 2.0 * (ys + 1) / h - 1.0],
                    axis=1)


def _relative(terrain: Terrain) -> np.ndarray:
    h, w = terrain.levels.shape
    ys, xs = np.divmod(np.arange(h * w), w)
    gx, gy = terrain.goal
    return np.stack([(xs - gx) / w, (ys - gy) / h], axis=1)


def _onehot(terrain: Terrain) -> np.ndarray:
    return np.eye(terrain.levels.size)


def _patch(terrain: Terrain, radius: int) -> np.ndarray:
    h, w = terrain.levels.shape
    pad = np.pad(terrain.levels.astype(np.float64), radius, constant_values=np.inf)
    ys, xs = np.divmod(np.arange(h * w), w)
    offsets = [(dx, dy) for dy in range(-radius, radius + 1) for dx in range(-radius, radius + 1)]
    here = terrain.levels.reshape(-1).astype(np.float64)
    diffs = np.stack([pad[ys + radius + dy, xs + radius + dx] - here for dx, dy in offsets], 1)
    diffs = np.clip(diffs, -2.0, 2.0) / 2.0  # inf (off map) clips to 2: impassable
    gx, gy = terrain.goal
    scale = float(max(h, w))
    position = np.stack([xs / scale, ys / scale, (gx - xs) / scale, (gy - ys) / scale], axis=1)
    return np.concatenate([diffs, position], axis=1)


def map_observation(levels: np.ndarray, cell: tuple[int, int], goal: tuple[int, int]) -> np.ndarray:
    """The ``map`` observation ``(4, H + 2, W + 2)`` float32 of a rover at ``cell`` (``[x, y]``)."""
    levels = np.asarray(levels)
    h, w = levels.shape
    x, y = cell
    obs = np.zeros((len(MAP_CHANNELS), h + 2, w + 2), dtype=np.float32)
    obs[0, 1:-1, 1:-1] = levels - levels[y, x]
    obs[1] = 1.0
    obs[1, 1:-1, 1:-1] = 0.0
    obs[2, y + 1, x + 1] = 1.0
    obs[3, goal[1] + 1, goal[0] + 1] = 1.0
    return obs


def _map(terrain: Terrain) -> np.ndarray:
    h, w = terrain.levels.shape
    base = map_observation(terrain.levels, (0, 0), terrain.goal)
    table = np.repeat(base[None], h * w, axis=0)
    flat_levels = terrain.levels.reshape(-1).astype(np.float32)
    table[:, 0, 1:-1, 1:-1] = terrain.levels[None].astype(np.float32) - flat_levels[:, None, None]
    table[:, 2] = 0.0
    ys, xs = np.divmod(np.arange(h * w), w)
    table[np.arange(h * w), 2, ys + 1, xs + 1] = 1.0
    return table


def observation_table(terrain: Terrain, kind: str = "vertices", patch_radius: int = 2) -> np.ndarray:
    """The ``(H * W, D)`` float32 table of observations for every cell (``(H * W, 4, H+2, W+2)``
    for ``map``)."""
    if kind == "vertices":
        table = _vertices(terrain)
    elif kind == "rectangle":
        table = _rectangle(terrain)
    elif kind == "relative":
        table = _relative(terrain)
    elif kind == "onehot":
        table = _onehot(terrain)
    elif kind == "index":
        table = np.arange(terrain.levels.size, dtype=np.float64)[:, None]
    elif kind == "patch":
        if patch_radius < 1:
            raise HopperError(f"env.patch_radius must be >= 1, got {patch_radius}")
        table = _patch(terrain, patch_radius)
    elif kind == "map":
        table = _map(terrain)
    else:
        raise HopperError(f"env.observation must be one of {OBSERVATIONS}, got {kind!r}")
    return table.astype(np.float32)
