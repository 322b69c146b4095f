"""Real small bodies (issue 14): §2.1 on meshes, sites, local gravity, the models themselves.

Tests marked ``bodies`` need the ``bodies`` extra (trimesh with Embree, polyhedral-gravity), and
those on real bodies the fetched shape models too: ``make test-bodies`` installs the extra and
fetches the models (``make bodies``; CI runs it). The rest (the cost-scale hooks, bad sites, the
missing-model message) run in the default suite, on made-up bodies with known answers.
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from hopper_rl.env.rules import Rewards, move, transition_table
from hopper_rl.errors import HopperError
from hopper_rl.oracle import build_model, min_energy_path, path_energy
from hopper_rl.terrain import Terrain, make_terrain
from hopper_rl.terrain.body import (
    BODIES,
    Body,
    BodySpec,
    body_terrain,
    hazard_share,
    load_body,
    longest_route_ends,
    site_terrain,
)
from hopper_rl.terrain.gravity import G, point_mass, polyhedron_acceleration

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# -- a made-up body with exact answers ----------------------------------------------------------

def _box(lo, hi):
    """Closed axis-aligned box, 12 triangles wound outwards."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], float)
    f = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                  [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])
    return v, f


A, B, C = 1000.0, 30.0, 200.0  # cube half-side, mesa height, mesa side (north-east quadrant of +x)


def _cube_with_mesa() -> Body:
    """A cube with a square mesa on its +x face, north-east of the face's centre. The mesa is a
    separate closed box standing on the face, so the vertical rays through it also cross the face
    beneath (as a ray over 67P's neck crosses a lobe and then the neck): the upper crossing must win."""
    cv, cf = _box((-A, -A, -A), (A, A, A))
    mv, mf = _box((A - 1.0, 0.0, 0.0), (A + B, C, C))
    spec = BodySpec("cube", "test cube", "-", (2 * A, 2 * A, 2 * A), None, 1000.0, 600.0, 10.0, "test")
    return Body(spec, np.concatenate([cv, mv]), np.concatenate([cf, mf + len(cv)]))


def _expected_levels(window, n, l):  # noqa: E741
    """Exact distances by hand: the site (0, 0) looks along +x; cell centres lie in the plane
    x = 0 at (y, z) = (east, north) offsets, and drop along -x onto the mesa top (x = A + B) or
    else onto the cube's face (x = A)."""
    cell = window / n
    east = (np.arange(n) + 0.5 - n / 2) * cell
    north = (n / 2 - np.arange(n) - 0.5) * cell
    gy, gz = np.meshgrid(east, north)
    on_mesa = (gy > 0) & (gy < C) & (gz > 0) & (gz < C)
    d = np.sqrt(np.where(on_mesa, A + B, A) ** 2 + gy**2 + gz**2)
    sea = 0.5 * (d.min() + d.max())
    alt = (d - sea) / l
    assert np.abs(alt - np.rint(alt)).min() > 1e-6  # no cell centre on a level boundary
    return np.ceil(alt).astype(int) - 1, on_mesa, d


@pytest.mark.bodies
def test_conversion_on_analytic_body_gives_exact_levels():
    body = _cube_with_mesa()
    t = site_terrain(body, 0.0, 0.0, 600.0, 12, 12, 10.0)
    expected, on_mesa, d = _expected_levels(600.0, 12, 10.0)
    assert np.array_equal(t.levels, expected)
    assert t.site.sea_level.d_near == pytest.approx(d.min(), abs=1e-6)
    assert t.site.sea_level.d_far == pytest.approx(d.max(), abs=1e-6)
    # the mesa lies north-east: top rows, right columns, and it is the high ground
    assert on_mesa[2:6, 6:10].all() and on_mesa.sum() == 16  # 200 m = 4 cells from the centre lines
    # each mesa cell is higher than its mirror image west of the centre line (same offset, no mesa)
    assert np.all(t.levels[2:6, 6:10] > t.levels[2:6, 5:1:-1])
    assert np.allclose(np.linalg.norm(t.site.points, axis=-1), d)


@pytest.mark.bodies
def test_any_grid_size_and_start_goal_kept():
    body = _cube_with_mesa()
    t = site_terrain(body, 0.0, 0.0, 600.0, 6, 12, 10.0, start=(0, 5), goal=(11, 0))
    assert t.levels.shape == (6, 12) and (t.start, t.goal) == ((0, 5), (11, 0))


def test_longest_route_ends_are_far_apart_in_the_largest_region():
    levels = np.zeros((5, 7), int)
    levels[:, 3] = 5  # a wall: two regions, the left 3 columns and the right 3
    levels[:, 4:] = 0
    levels[0, 0] = 9
    a, b = longest_route_ends(levels)
    # both ends in one region, at its far corners
    assert {a, b} == {(4, 0), (6, 4)} or {a, b} == {(4, 4), (6, 0)}
    with pytest.raises(HopperError, match="no two cells"):
        longest_route_ends(np.array([[0, 5], [5, 0]]))


def test_hazard_share_counts_neighbour_pairs():
    assert hazard_share(np.array([[0, 2], [0, 1]])) == 0.25  # pairs 0-2 (hazard), 0-1, 0-0, 2-1
    assert hazard_share(np.zeros((3, 3), int)) == 0.0


# -- site checks and the missing-model error ----------------------------------------------------

@pytest.mark.parametrize("lat", [90.5, -91.0, float("nan")])
def test_latitude_out_of_range_refused(lat):
    with pytest.raises(HopperError, match="outside .* range"):
        body_terrain("phobos", (lat, 0.0), models="/nonexistent")


def test_moon_latitude_range_is_the_maps():
    with pytest.raises(HopperError, match=r"outside the Moon.*\[-89\.8, 89\.8\]"):
        body_terrain("moon", (89.9, 0.0), models="/nonexistent")


def test_window_wider_than_body_refused():
    with pytest.raises(HopperError, match="terrain.window"):
        site_terrain(_cube_with_mesa(), 0.0, 0.0, 5000.0, 10, 10, 10.0)


def test_unknown_body_refused():
    with pytest.raises(HopperError, match="terrain.body must be one of"):
        body_terrain("bennu")


def _cli(module, *args, env=None):
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, cwd=REPO,
                          env={**os.environ, **(env or {})}, timeout=120)


def test_missing_model_cache_is_one_line_naming_make_bodies(tmp_path):
    r = _cli("hopper_rl.plan", "terrain=body", "terrain.body=67P", env={"HOPPER_RL_BODIES": str(tmp_path)})
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "make bodies" in lines[0]


def test_cli_site_out_of_range_is_one_line():
    r = _cli("hopper_rl.plan", "terrain=body", "terrain.body=ida", "terrain.site=[-95,10]")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "error: site latitude -95.0 is outside 243 Ida's range [-90.0, 90.0] degrees"]


# -- gravity --------------------------------------------------------------------------------------

@pytest.mark.bodies
def test_polyhedron_gravity_tends_to_point_mass_far_away():
    v, f = _box((-3000.0, -2000.0, -1000.0), (3000.0, 2000.0, 1000.0))  # 6 x 4 x 2 km, elongated
    rho = 2000.0
    mass = rho * 6000.0 * 4000.0 * 2000.0
    # 100 x the long half-axis and more; off the symmetry axes (a point whose projection falls on a
    # face's diagonal is singular for the method: it gives NaN, which the wrapper refuses)
    far = np.array([[6e5, 1.1e4, -2.3e4], [1.7e4, -6e5, 3.1e4], [3e5, 3.3e5, 2.9e5]])
    g_poly = polyhedron_acceleration(v, f, rho, far)
    g_pm = point_mass(mass, far)
    rel = np.linalg.norm(g_poly - g_pm, axis=1) / np.linalg.norm(g_pm, axis=1)
    assert rel.max() < 1e-3  # the quadrupole term ~ (a / r)^2 = 1e-4
    near = np.array([[3001.0, 13.0, -7.0], [11.0, -17.0, 1001.0]])  # off the long and the short axis' ends
    g_near = np.linalg.norm(polyhedron_acceleration(v, f, rho, near), axis=1)
    assert g_near[1] > g_near[0]  # closer to the centre of mass on the short axis: stronger pull
    # near the surface it is not a point mass (at the long end the near face pulls hard: +56 %)
    assert abs(g_near[0] / (G * mass / np.linalg.norm(near[0]) ** 2) - 1.0) > 0.3


@pytest.mark.bodies
def test_relative_gravity_on_a_cube_face_is_near_one():
    body = _cube_with_mesa()
    t = site_terrain(body, 0.0, 0.0, 600.0, 6, 6, 10.0, gravity=True)
    # a cube's face is not far from its volume-equivalent sphere, so |g| there is near G M / R_eq^2
    assert t.cost_scale.shape == (6, 6)
    assert np.all((t.cost_scale > 0.9) & (t.cost_scale < 1.2))


# -- the optional energy model in the rules, the environment's table and the oracle -----------

def test_cost_scale_reaches_env_table_and_oracle_identically():
    rng = np.random.default_rng(0)
    levels = rng.integers(0, 3, size=(6, 7))
    scale = rng.uniform(0.3, 1.7, size=(6, 7))
    t = Terrain(levels, (0, 0), (6, 5), cost_scale=scale)
    rewards = Rewards()
    for off_map in ("blocked", "hazard"):
        table = transition_table(t.levels, t.goal, rewards, off_map, cost_scale=t.cost_scale)
        model = build_model(t, rewards, off_map)
        assert np.array_equal(table.reward, model.reward)  # bit for bit
        assert np.array_equal(table.next_state, model.next_state)
    # a hop from (0,0) to (1,0) is scaled by the mean gravity of the two cells; hazard and goal are not
    t2 = Terrain(np.array([[0, 1, 3]]), (0, 0), (1, 0), cost_scale=np.array([[0.5, 1.5, 2.0]]))
    step = move(t2.levels, (0, 0), 3, t2.goal, rewards, "blocked", t2.cost_scale)
    assert step.reward == -0.1 * 1.0 + 10.0
    assert move(t2.levels, (1, 0), 3, (0, 0), rewards, "blocked", t2.cost_scale).reward == -5.0


def test_cost_scale_off_is_bit_identical_and_ones_change_nothing():
    rng = np.random.default_rng(1)
    levels = rng.integers(0, 3, size=(8, 8))
    base = transition_table(levels, (7, 7), Rewards())
    ones = transition_table(levels, (7, 7), Rewards(), cost_scale=np.ones((8, 8)))
    assert np.array_equal(base.reward, ones.reward)
    t0 = Terrain(levels, (0, 0), (7, 7))
    assert build_model(t0).cost_scale is None


def test_low_gravity_route_is_preferred_and_path_energy_matches():
    # two routes of equal length: over the west ridge or over the east ridge (one hop + one roll each)
    levels = np.array([[0, 0, 0], [1, 0, 1], [0, 0, 0]])
    levels[1, 1] = 9  # the middle is a wall: go left or right
    t_plain = Terrain(levels, (1, 0), (1, 2))
    west_light = np.array([[1.0, 1.0, 1.0], [0.2, 1.0, 1.8], [1.0, 1.0, 1.0]])
    t_g = Terrain(levels, (1, 0), (1, 2), cost_scale=west_light)
    east_light = west_light[:, ::-1].copy()
    t_g2 = Terrain(levels, (1, 0), (1, 2), cost_scale=east_light)
    p_plain = min_energy_path(build_model(t_plain))
    p_west = min_energy_path(build_model(t_g))
    p_east = min_energy_path(build_model(t_g2))
    assert p_plain.energy == pytest.approx(0.15)
    assert (0, 1) in p_west.path and (2, 1) in p_east.path
    # hop (0,0)->(0,1): mean 0.6; roll (0,1)->(0,2): mean 0.6 -> 0.6 * 0.15
    assert p_west.energy == pytest.approx(0.6 * 0.15)
    assert path_energy(build_model(t_g), p_west.path) == pytest.approx(p_west.energy)
    # the env's own rewards along the oracle's path sum to minus its energy
    table = transition_table(t_g.levels, t_g.goal, Rewards(), cost_scale=t_g.cost_scale)
    total = 0.0
    for a, b in zip(p_west.path, p_west.path[1:], strict=False):
        s = t_g.index(a)
        act = next(k for k in range(4) if table.next_state[s, k] == t_g.index(b))
        total += table.reward[s, act] - (10.0 if table.reached_goal[s, act] else 0.0)
    assert -total == pytest.approx(p_west.energy)


def test_bad_cost_scale_refused():
    with pytest.raises(HopperError, match="cost_scale"):
        Terrain(np.zeros((2, 2), int), (0, 0), (1, 1), cost_scale=np.array([[1.0, 0.0], [1.0, 1.0]]))
    with pytest.raises(HopperError, match="cost_scale"):
        Terrain(np.zeros((2, 2), int), (0, 0), (1, 1), cost_scale=np.ones((3, 2)))


def test_make_terrain_composes_body_config_and_refuses_bad_site():
    with pytest.raises(HopperError, match="terrain.site"):
        make_terrain({"_target_": "hopper_rl.terrain.body.body_terrain", "body": "67P", "site": "north"})


# -- the fetched models (make bodies) -------------------------------------------------------------

MESH_BODIES = [k for k, s in BODIES.items() if not s.dem]


@pytest.mark.bodies
@pytest.mark.parametrize("key", MESH_BODIES)
def test_model_units_and_size_match_the_published_body(key):
    body = load_body(key)
    s = body.spec
    # principal axes of the solid's inertia, extents along them (metres -> km)
    v = body.vertices
    tri = v[body.faces]
    cov = np.einsum("ni,nj->ij", v, v)  # a rough frame is enough for extents
    _, axes = np.linalg.eigh(cov)
    proj = v @ axes
    ext = np.sort(proj.max(0) - proj.min(0))[::-1] / 1000.0
    ref = np.array(s.extent_km)
    ext = ext[: len(ref)]  # 67P: only its overall length and width are published as such
    # kilometres, and the body's real size: the longest extent within 15 %, the volume within 10 %.
    # The shorter axes are looser (extents along our axes are not the published ellipsoid's, and
    # Stellarium's Ida is thicker than Thomas' 18.6 km: 25.6 km, yet of the published volume).
    assert ext[0] == pytest.approx(ref[0], rel=0.15), (key, ext, ref)
    assert np.all(np.abs(ext - ref) / ref < 0.4), (key, ext, ref)
    if s.volume_km3 is not None:
        assert body.volume_m3 / 1e9 == pytest.approx(s.volume_km3, rel=0.1)
    # the origin is the centre of mass of the homogeneous solid
    vol6 = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))
    com = (vol6[:, None] * tri.sum(1)).sum(0) / (4.0 * vol6.sum())
    assert np.linalg.norm(com) < 1e-6 * ref[0] * 1000.0
    assert vol6.sum() > 0  # wound outwards


@pytest.mark.bodies
def test_moon_dem_units_and_range():
    body = load_body("moon")
    assert body.dem.shape == (512, 1024)
    # LOLA: the lowest point (Antoniadi, -9.1 km) and highest (Selenean summit, +10.8 km); the
    # 10 km pixels smooth both a little
    assert -9.2e3 < body.dem.min() < -7.5e3 and 9.0e3 < body.dem.max() < 10.9e3
    assert body.mean_radius_m == pytest.approx(1737.4e3, rel=2e-3)


@pytest.mark.bodies
def test_phobos_gravity_far_away_is_its_point_mass_and_surface_g_is_published():
    body = load_body("phobos")
    far = np.array([[2e6, 0, 0], [0, 0, -2e6]])
    g = polyhedron_acceleration(body.vertices, body.faces, body.spec.density, far)
    assert np.allclose(g, point_mass(body.mass_kg, far), rtol=1e-3)
    t = body_terrain("phobos", (0.0, 0.0), height=4, width=4, gravity=True)
    g_surface = t.cost_scale * G * body.mass_kg / body.mean_radius_m**2
    assert np.all((g_surface > 0.0035) & (g_surface < 0.0065))  # Phobos: 0.0057 m/s^2 mean, less at its ends


@pytest.mark.bodies
def test_real_site_plan_and_sites_command():
    r = _cli("hopper_rl.sites", "sites.bodies=[67P]", "sites.lat_step=60", "sites.lon_step=120")
    assert r.returncode == 0, r.stderr
    rows = [json.loads(line) for line in r.stdout.splitlines()]
    found = [row for row in rows if "site" in row]
    assert rows[-1] == {"body": "67P", "windows_with_route": rows[-1]["windows_with_route"],
                        "found": len(found), "min_steps": 30}
    assert found and all(row["steps"] >= 30 for row in found)
    row = found[0]
    p = _cli("hopper_rl.plan", "terrain=body", "terrain.body=67P", f"terrain.site=[{row['site'][0]},{row['site'][1]}]")
    assert p.returncode == 0, p.stderr
    plan = json.loads(p.stdout)
    assert plan["min_energy"]["steps"] == row["steps"] and plan["min_energy"]["energy"] == row["energy"]
    m = plan["map"]
    assert sum(m["levels"].values()) == 900 and m["start"] == row["start"] and m["goal"] == row["goal"]
    assert m["hazard_share"] == row["hazard_share"]
    assert m["d_n_m"] < m["sea_level_m"] < m["d_f_m"]
    assert math.isclose(m["sea_level_m"], 0.5 * (m["d_n_m"] + m["d_f_m"]), abs_tol=1e-3)


def test_environment_steps_with_the_oracles_gravity_scaled_rewards():
    import torch
    from tensordict import TensorDict

    from hopper_rl.env import HopperEnv

    rng = np.random.default_rng(3)
    levels = rng.integers(0, 2, size=(5, 5))
    t = Terrain(levels, (0, 0), (4, 4), cost_scale=rng.uniform(0.4, 1.6, size=(5, 5)))
    env = HopperEnv(t, num_envs=1)
    model = build_model(t)
    assert np.array_equal(env.table.reward, model.reward)
    # one real step: right from the start
    env.reset()
    out = env.step(TensorDict({"action": torch.tensor([3])}, batch_size=[1]))
    assert out["next", "reward"].item() == pytest.approx(model.reward[0, 3], rel=1e-6)  # float32 in the env


@pytest.mark.bodies
def test_recording_holds_the_body_with_window_and_draped_paths(tmp_path):
    from hopper_rl.record.geometry import BODY_LIFT
    from hopper_rl.record.readback import component_values, row_counts
    from hopper_rl.record.rerun_recorder import RerunRecorder

    t = site_terrain(_cube_with_mesa(), 0.0, 0.0, 600.0, 12, 12, 10.0)
    path = min_energy_path(build_model(t)).path
    rec = RerunRecorder(tmp_path / "r.rrd", "body")
    rec.start(t, path)
    rec.log_greedy(3, 30, path[:4], False, None)
    rec.close()
    counts = row_counts(tmp_path / "r.rrd")
    for e in ("mesh", "window", "oracle", "greedy", "start", "goal"):
        assert counts.get(f"/body3d/{e}") == 1, e
    mesh = component_values(tmp_path / "r.rrd", "body3d/mesh", "Mesh3D:vertex_positions")[0][1]
    assert np.allclose(mesh, t.site.body_vertices / 1000.0, atol=1e-4)  # the whole body, in km
    strip = np.array(component_values(tmp_path / "r.rrd", "body3d/oracle", "LineStrips3D:strips")[0][1][0])
    expected = np.array([t.site.points[y, x] for x, y in path])
    expected *= 1.0 + BODY_LIFT * 600.0 / np.linalg.norm(expected, axis=1, keepdims=True)
    assert np.allclose(strip, expected / 1000.0, atol=1e-4)  # draped on the surface under each cell
    outline = np.array(component_values(tmp_path / "r.rrd", "body3d/window", "LineStrips3D:strips")[0][1][0])
    assert np.allclose(outline[0], outline[-1])  # closed
    # the outline's corners: 300 m east/west and north/south of the site's ray, dropped onto the
    # cube's face, then lifted radially by 1 % of the window
    assert np.abs(outline[:, 1]).max() == pytest.approx(0.3, rel=0.01)
    assert np.abs(outline[:, 2]).max() == pytest.approx(0.3, rel=0.01)
    assert np.abs(outline[:, 0]).min() == pytest.approx(A / 1000.0, rel=0.01)
    greedy = component_values(tmp_path / "r.rrd", "body3d/greedy", "LineStrips3D:strips")
    assert len(greedy[0][1][0]) == 4


def _outer_radii(body, lats, lons):
    la, lo = np.meshgrid(np.radians(lats), np.radians(lons), indexing="ij")
    d = np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], -1).reshape(-1, 3)
    return body.outer_radius(d).reshape(la.shape), d.reshape(*la.shape, 3)


@pytest.mark.bodies
def test_named_sites_are_where_the_exp_files_say():
    # 67P's neck: the surface closest to the centre of mass, over the saddle at about (72, -40)
    comet = load_body("67P")
    lats, lons = np.arange(-87.0, 88.0, 3.0), np.arange(-180.0, 180.0, 3.0)
    r, _ = _outer_radii(comet, lats, lons)
    i, j = np.unravel_index(np.argmin(r), r.shape)
    assert 65 <= lats[i] <= 80 and -60 <= lons[j] <= -15 and r[i, j] < 0.3 * comet.mean_radius_m
    # Phobos' Stickney: on the equator, the deepest dip below the body's best-fit ellipsoid is near
    # lon 40 (model frame), with the raised rim east of it near lon 60
    moon = load_body("phobos")
    lats, lons = np.arange(-88.0, 89.0, 2.0), np.arange(-180.0, 180.0, 2.0)
    r, d = _outer_radii(moon, lats, lons)
    coef, *_ = np.linalg.lstsq(d.reshape(-1, 3) ** 2, 1.0 / r.reshape(-1) ** 2, rcond=None)
    rel = r * np.sqrt(d**2 @ coef) - 1.0  # radius over the ellipsoid's, minus one
    eq = rel[np.argmin(np.abs(lats))]
    assert 34 <= lons[np.argmin(eq)] <= 46 and eq.min() < -0.08
    rim = eq[(lons >= 52) & (lons <= 66)]
    assert rim.max() > 0.05


def test_checkpoint_keeps_the_gravity_costs_and_leaves_plain_maps_as_they_were():
    from hopper_rl.train.checkpoint import terrain_from_state, terrain_state

    levels = np.array([[0, 1], [1, 2]])
    plain = Terrain(levels, (0, 0), (1, 1))
    assert "cost_scale" not in terrain_state(plain)  # checkpoints of the paper's maps unchanged
    scale = np.array([[0.5, 0.75], [1.25, 1.0 / 3.0]])
    back = terrain_from_state(terrain_state(Terrain(levels, (0, 0), (1, 1), cost_scale=scale)))
    assert np.array_equal(back.cost_scale, scale)  # bit for bit: evaluate scores with the same costs
