"""Geometry for the recording: cell paths as pixel coordinates, perturbation crosses, 3-D meshes.

Cells are ``(x, y)`` = (column, row). In the image a cell covers pixels ``[x, x+1) x [y, y+1)``, so a
path through cell centres is ``(x + 0.5, y + 0.5)`` and overlays the level-map image. The 3-D view
uses the same x and y, so x (columns, east) and y (rows, south) stay right and down as in the
image; a right-handed frame with those two axes has z pointing down, so the 3-D data carry
z = -height (in levels) and the view is declared right/back/down (``RBD``). Declaring z up
instead would make the frame left-handed, and the viewer would show the map mirrored.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hopper_rl.record.colours import level_colours
from hopper_rl.terrain.level_map import Terrain

PATH_LIFT = 0.2  # 3-D paths float this far above the surface so the mesh does not hide them


def cell_centres(cells: Sequence[Sequence[int]]) -> np.ndarray:
    """``(N, 2)`` float32 pixel coordinates of cell centres."""
    arr = np.asarray(cells, dtype=np.float32).reshape(-1, 2)
    return arr + np.float32(0.5)


def crosses(cells: Sequence[Sequence[int]], half: float = 0.35) -> list[np.ndarray]:
    """Two diagonal segments per cell (an X), as line strips: Points2D has no marker shapes."""
    c = cell_centres(cells)
    strips: list[np.ndarray] = []
    for x, y in c:
        strips.append(np.array([[x - half, y - half], [x + half, y + half]], dtype=np.float32))
        strips.append(np.array([[x - half, y + half], [x + half, y - half]], dtype=np.float32))
    return strips


@dataclass(frozen=True)
class Mesh:
    positions: np.ndarray  # (V, 3) float32
    triangles: np.ndarray  # (T, 3) uint32
    normals: np.ndarray  # (V, 3) float32
    colours: np.ndarray  # (V, 3) uint8
    cell_height: np.ndarray  # (H, W) float32: the surface height at each cell centre, for paths


def _quads(corners: np.ndarray, normal: np.ndarray, colour: np.ndarray) -> tuple[np.ndarray, ...]:
    """``corners`` (Q, 4, 3), per-quad ``normal`` (Q, 3) and ``colour`` (Q, 3) -> flat vertex arrays."""
    q = corners.shape[0]
    pos = corners.reshape(-1, 3)
    base = (np.arange(q, dtype=np.uint32) * 4)[:, None]
    tris = np.concatenate([base + np.array([0, 1, 2], np.uint32), base + np.array([0, 2, 3], np.uint32)])
    nrm = np.repeat(normal, 4, axis=0)
    col = np.repeat(colour, 4, axis=0)
    return pos, tris, nrm, col


def _walls(x0, y0, x1, y1, zlo, zhi, normal, colour) -> tuple[np.ndarray, ...]:
    corners = np.stack(
        [
            np.stack([x0, y0, zlo], -1),
            np.stack([x1, y1, zlo], -1),
            np.stack([x1, y1, zhi], -1),
            np.stack([x0, y0, zhi], -1),
        ],
        axis=1,
    )
    return _quads(corners, normal, colour)


def _shade(colour: np.ndarray, factor: float) -> np.ndarray:
    # The viewer's lighting is soft; darkening the walls as well keeps plateau edges readable.
    return (colour.astype(np.float32) * factor).astype(np.uint8)


def blocky_mesh(levels: np.ndarray) -> Mesh:
    """Each cell a flat top at its level, with vertical walls at level changes and round the edge.

    A plateau map is a stack of flat steps, so interpolating between cell centres would invent
    slopes that the rover's move rules (walk / roll / hop between levels) do not have.
    """
    h = np.asarray(levels, dtype=np.float32)
    rows, cols = h.shape
    rgb = level_colours(levels).reshape(-1, 3)
    base = float(h.min()) - 1.0
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float32)
    x, y, z = xx.ravel(), yy.ravel(), h.ravel()
    tops = np.stack(
        [np.stack([x, y, z], -1), np.stack([x + 1, y, z], -1),
         np.stack([x + 1, y + 1, z], -1), np.stack([x, y + 1, z], -1)],
        axis=1,
    )
    parts = [_quads(tops, np.tile([0.0, 0.0, 1.0], (len(z), 1)), rgb)]

    # Walls between column neighbours (edge x = c + 1) and row neighbours (edge y = r + 1).
    left, right = h[:, :-1], h[:, 1:]
    r_idx, c_idx = np.nonzero(left != right)
    if len(r_idx):
        hi_left = left[r_idx, c_idx] > right[r_idx, c_idx]
        ex = (c_idx + 1).astype(np.float32)
        ey = r_idx.astype(np.float32)
        zlo = np.minimum(left[r_idx, c_idx], right[r_idx, c_idx])
        zhi = np.maximum(left[r_idx, c_idx], right[r_idx, c_idx])
        hi_cell = np.where(hi_left, r_idx * cols + c_idx, r_idx * cols + c_idx + 1)
        normal = np.zeros((len(r_idx), 3), np.float32)
        normal[:, 0] = np.where(hi_left, 1.0, -1.0)
        parts.append(_walls(ex, ey, ex, ey + 1, zlo, zhi, normal, _shade(rgb[hi_cell], 0.75)))
    top, bottom = h[:-1, :], h[1:, :]
    r_idx, c_idx = np.nonzero(top != bottom)
    if len(r_idx):
        hi_top = top[r_idx, c_idx] > bottom[r_idx, c_idx]
        ey = (r_idx + 1).astype(np.float32)
        ex = c_idx.astype(np.float32)
        zlo = np.minimum(top[r_idx, c_idx], bottom[r_idx, c_idx])
        zhi = np.maximum(top[r_idx, c_idx], bottom[r_idx, c_idx])
        hi_cell = np.where(hi_top, r_idx * cols + c_idx, (r_idx + 1) * cols + c_idx)
        normal = np.zeros((len(r_idx), 3), np.float32)
        normal[:, 1] = np.where(hi_top, 1.0, -1.0)
        parts.append(_walls(ex, ey, ex + 1, ey, zlo, zhi, normal, _shade(rgb[hi_cell], 0.6)))

    # Skirt round the map edge down to a common base, so the terrain reads as a solid block.
    r = np.arange(rows, dtype=np.float32)
    c = np.arange(cols, dtype=np.float32)
    for xs0, ys0, xs1, ys1, zs, cells, nrm, f in (
        (np.zeros(rows, np.float32), r, np.zeros(rows, np.float32), r + 1, h[:, 0],
         np.arange(rows) * cols, (-1, 0, 0), 0.75),
        (np.full(rows, cols, np.float32), r, np.full(rows, cols, np.float32), r + 1, h[:, -1],
         np.arange(rows) * cols + cols - 1, (1, 0, 0), 0.75),
        (c, np.zeros(cols, np.float32), c + 1, np.zeros(cols, np.float32), h[0, :],
         np.arange(cols), (0, -1, 0), 0.6),
        (c, np.full(cols, rows, np.float32), c + 1, np.full(cols, rows, np.float32), h[-1, :],
         (rows - 1) * cols + np.arange(cols), (0, 1, 0), 0.6),
    ):
        n = len(zs)
        parts.append(_walls(xs0, ys0, xs1, ys1, np.full(n, base, np.float32), zs,
                            np.tile(np.asarray(nrm, np.float32), (n, 1)), _shade(rgb[cells], f)))
    return _merge(parts, cell_height=h)


def smooth_mesh(levels: np.ndarray, altitude: np.ndarray) -> Mesh:
    """A height field through the cell centres, from a surface's altitude rescaled to levels.

    Altitude is in metres (or dimensionless); rescaling its span to the level span keeps the
    vertical exaggeration the same as for plateau maps, whatever the level height ``l`` was.
    """
    lv = np.asarray(levels, dtype=np.float64)
    alt = np.asarray(altitude, dtype=np.float64)
    rows, cols = alt.shape
    alt_span = float(np.ptp(alt))
    lv_span = float(np.ptp(lv))
    scale = lv_span / alt_span if alt_span > 0 and lv_span > 0 else 1.0
    z = ((alt - alt.mean()) * scale + lv.mean()).astype(np.float32)
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float32)
    pos = np.stack([xx + 0.5, yy + 0.5, z], -1).reshape(-1, 3)
    if rows > 1 and cols > 1:
        i = np.arange(rows * cols, dtype=np.uint32).reshape(rows, cols)
        a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
        tris = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)])
        dzdy, dzdx = np.gradient(z.astype(np.float64))
    else:  # a single row or column has no area; keep the vertices so paths still get heights
        tris = np.zeros((0, 3), np.uint32)
        dzdy = dzdx = np.zeros_like(z, dtype=np.float64)
    nrm = np.stack([-dzdx, -dzdy, np.ones_like(dzdx)], -1).reshape(-1, 3)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return Mesh(pos.astype(np.float32), tris.astype(np.uint32), nrm.astype(np.float32),
                level_colours(levels).reshape(-1, 3), z)


def terrain_mesh(terrain: Terrain) -> Mesh:
    """The 3-D terrain in view coordinates (z = -height; see the module docstring)."""
    if terrain.altitude is not None and np.shape(terrain.altitude) == terrain.levels.shape:
        mesh = smooth_mesh(terrain.levels, terrain.altitude)
    else:
        mesh = blocky_mesh(terrain.levels)
    # Mirroring z maps positions and normals alike (a diagonal orthogonal map).
    flip = np.array([1.0, 1.0, -1.0], np.float32)
    return Mesh(mesh.positions * flip, mesh.triangles, mesh.normals * flip, mesh.colours, mesh.cell_height)


def _merge(parts: list[tuple[np.ndarray, ...]], cell_height: np.ndarray) -> Mesh:
    pos, tris, nrm, col = [], [], [], []
    offset = 0
    for p, t, n, c in parts:
        pos.append(p)
        tris.append(t + np.uint32(offset))
        nrm.append(n)
        col.append(c)
        offset += len(p)
    return Mesh(
        np.concatenate(pos).astype(np.float32),
        np.concatenate(tris).astype(np.uint32),
        np.concatenate(nrm).astype(np.float32),
        np.concatenate(col).astype(np.uint8),
        cell_height.astype(np.float32),
    )


def path_3d(cells: Sequence[Sequence[int]], mesh: Mesh) -> np.ndarray:
    """``(N, 3)`` points of a cell path on the mesh surface, in view coordinates (z = -height).

    Lifted by PATH_LIFT so the surface does not hide the line.
    """
    c = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    xy = c.astype(np.float32) + np.float32(0.5)
    z = -(mesh.cell_height[c[:, 1], c[:, 0]] + np.float32(PATH_LIFT))
    return np.column_stack([xy, z]).astype(np.float32)


# -- a real body in 3-D (terrain=body): the whole mesh, the window outlined, paths draped on it ----

BODY_VIEW_UNIT = 1000.0  # metres per view unit: the body view is in kilometres
BODY_LIFT = 0.01  # paths and the outline float this share of the window above the surface


@dataclass(frozen=True)
class BodyScene:
    positions: np.ndarray  # (V, 3) float32, km, body frame (origin: centre of mass)
    triangles: np.ndarray  # (T, 3) uint32
    normals: np.ndarray  # (V, 3) float32, area-weighted vertex normals
    outline: np.ndarray  # (K, 3) float32: the window's edge on the surface, closed
    cell_points: np.ndarray  # (H, W, 3) float32: the surface under each cell centre, lifted
    eye: tuple[float, float, float]  # a camera position looking down on the site


def body_scene(site) -> BodyScene:  # noqa: ANN001 - a hopper_rl.terrain.body.Site
    """The view data for a map on a real body, from its :class:`~hopper_rl.terrain.body.Site`."""
    v = np.asarray(site.body_vertices, np.float64)
    f = np.asarray(site.body_faces, np.int64)
    tri = v[f]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 x area: area-weighted
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], face_n)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-30)

    def lifted(p: np.ndarray) -> np.ndarray:
        r = np.linalg.norm(p, axis=-1, keepdims=True)
        return p * (1.0 + BODY_LIFT * site.window_m / r)

    centre = np.asarray(site.points, np.float64).reshape(-1, 3).mean(0)
    radius = float(np.linalg.norm(v, axis=1).max())
    eye = centre / np.linalg.norm(centre) * 2.2 * radius / BODY_VIEW_UNIT
    return BodyScene(
        (v / BODY_VIEW_UNIT).astype(np.float32), f.astype(np.uint32), vn.astype(np.float32),
        (lifted(np.asarray(site.outline, np.float64)) / BODY_VIEW_UNIT).astype(np.float32),
        (lifted(np.asarray(site.points, np.float64)) / BODY_VIEW_UNIT).astype(np.float32),
        (float(eye[0]), float(eye[1]), float(eye[2])),
    )


def body_path(cells: Sequence[Sequence[int]], scene: BodyScene) -> np.ndarray:
    """``(N, 3)`` points of a cell path draped on the body (km), one per cell centre."""
    c = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    return scene.cell_points[c[:, 1], c[:, 0]].astype(np.float32)
