"""Surface gravity of a small body, for the optional gravity-scaled energy model.

The body is a constant-density polyhedron (its shape model), evaluated with PyPI
``polyhedral-gravity`` (Tsoulis' line-integral method: exact for a homogeneous polyhedron, valid on
and outside the surface). :func:`point_mass` is the far-field limit it is tested against. No
rotation: the centrifugal term (up to ~20 % on 67P's neck, a few % on Phobos) is left out, like
the paper's model leaves gravity out altogether.
"""

from __future__ import annotations

import numpy as np

from hopper_rl.errors import HopperError

G = 6.67430e-11  # m^3 kg^-1 s^-2 (CODATA 2018)


def polyhedron_acceleration(vertices_m: np.ndarray, faces: np.ndarray, density: float,
                            points_m: np.ndarray) -> np.ndarray:
    """Gravitational acceleration (m/s^2, ``(N, 3)``) of a homogeneous polyhedron at ``points_m``.

    ``vertices_m`` in metres, faces wound outwards (counter-clockwise seen from outside),
    ``density`` in kg/m^3.
    """
    try:
        import polyhedral_gravity as pg
    except ImportError:  # a missing dependency is an error, never a silent change of model
        raise HopperError("terrain.gravity needs polyhedral-gravity: pip install -e '.[bodies]'") from None
    if not density > 0:
        raise HopperError(f"density must be positive, got {density}")
    # The O(F^2) integrity check takes minutes on Phobos' 31 000 faces; the loader guarantees the
    # outward winding instead (positive signed volume, tested in tests/test_body.py).
    poly = pg.Polyhedron((np.asarray(vertices_m, np.float64), np.asarray(faces, np.int64)), float(density),
                         normal_orientation=pg.NormalOrientation.OUTWARDS,
                         integrity_check=pg.PolyhedronIntegrity.DISABLE)
    pts = np.asarray(points_m, np.float64).reshape(-1, 3)
    results = pg.evaluate(poly, [tuple(p) for p in pts], parallel=False)
    acc = np.array([r[1] for r in results], dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(acc)):
        bad = int((~np.isfinite(acc)).any(axis=1).sum())
        raise HopperError(f"the polyhedral gravity model is singular at {bad} point(s)")
    return acc


def point_mass(mass_kg: float, points_m: np.ndarray) -> np.ndarray:
    """Acceleration ``-G M r / |r|^3`` of a point mass at the origin, ``(N, 3)`` m/s^2."""
    pts = np.asarray(points_m, np.float64).reshape(-1, 3)
    r = np.linalg.norm(pts, axis=1, keepdims=True)
    return -G * float(mass_kg) * pts / r**3
