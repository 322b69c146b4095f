import numpy as np
import pytest

from hopper_rl.errors import HopperError
from hopper_rl.terrain import (
    Terrain,
    altitude_to_levels,
    discrete,
    distances_to_levels,
    load_levels,
    make_terrain,
    perturb,
    sea_level,
    surface_a,
    surface_b,
)
from hopper_rl.terrain.files import save_csv


def test_level_intervals_and_boundaries():
    l = 0.1  # noqa: E741
    alt = np.array([0.05, 0.1, 0.1000001, 0.15, 0.2, 0.0, -0.05, -0.1, -0.15, 0.3, 0.7, -0.3])
    # (k*l, (k+1)*l] -> k ; a boundary takes the lower level
    expected = [0, 0, 1, 1, 1, -1, -1, -2, -2, 2, 6, -4]
    assert altitude_to_levels(alt, l).tolist() == expected


def test_level_rejects_bad_bouncing_height_and_nan():
    # the one-line messages a user sees (exact text: they are the interface of bad input)
    with pytest.raises(HopperError, match=r"^bouncing height l must be positive, got 0$"):
        altitude_to_levels(np.zeros(3), 0)
    with pytest.raises(HopperError, match=r"^altitude grid holds NaN or infinite values$"):
        altitude_to_levels(np.array([0.0, np.nan]), 1.0)
    for bad in (np.array([]), np.array([1.0, np.inf])):
        with pytest.raises(HopperError, match=r"^distances must be a non-empty array of finite numbers$"):
            sea_level(bad, 1.0)
    one = sea_level(np.array([7.0]), 0.5)  # a one-cell region is a region
    assert (one.d_near, one.d_far, one.radius, one.num_intervals) == (7.0, 7.0, 7.0, 0.0)


def test_sea_level_quantities():
    d = np.array([[100.0, 101.0], [102.0, 104.0]])
    sl = sea_level(d, 0.5)
    assert (sl.d_near, sl.d_far, sl.radius, sl.max_difference, sl.num_intervals) == (
        100.0, 104.0, 102.0, 4.0, 8.0)
    levels, _ = distances_to_levels(d, 0.5)
    # altitudes -2, -1, 0, 2 -> levels -5, -3, -1, 3
    assert levels.tolist() == [[-5, -3], [-1, 3]]


@pytest.mark.parametrize("gen", [discrete, surface_a, surface_b])
def test_generators_are_reproducible_and_any_size(gen):
    a, b = gen(), gen()
    assert a.levels.shape == (30, 30)
    assert np.array_equal(a.levels, b.levels)
    small = gen(height=12, width=9, start=(0, 0), goal=(8, 11))
    assert small.levels.shape == (12, 9)


def test_discrete_seed_changes_map():
    assert not np.array_equal(discrete(seed=1).levels, discrete(seed=2).levels)


def test_paper_cells():
    t = make_terrain({"_target_": "hopper_rl.terrain.discrete", "start": [2, 27], "goal": [26, 3]})
    assert (t.start, t.goal) == ((2, 27), (26, 3))
    assert t.level((2, 27)) == t.levels[27, 2]


@pytest.mark.parametrize("percent,count", [(1, 9), (2, 18), (3, 27), (4, 36)])
def test_perturbation_counts_and_reproducibility(percent, count):
    base = surface_b()
    p = perturb(base, percent, seed=3)
    q = perturb(base, percent, seed=3)
    assert len(p.perturbed) == count and p.perturbed == q.perturbed
    diff = p.levels - base.levels
    assert np.count_nonzero(diff) == count
    assert set(np.abs(diff[diff != 0]).tolist()) == {1}
    assert all(diff[y, x] != 0 for x, y in p.perturbed)
    assert diff[base.start[1], base.start[0]] == 0 and diff[base.goal[1], base.goal[0]] == 0
    assert perturb(base, percent, seed=4).perturbed != p.perturbed


@pytest.mark.parametrize("seed", range(5))
def test_perturbation_excludes_start_and_goal(seed):
    # On 900 cells a few percent almost never draws the start or goal, so the test above cannot
    # tell whether they are excluded. Here 7 of 9 cells change: drawn from all 9, the start or the
    # goal would be among them with probability 35/36 for each seed.
    base = Terrain(np.zeros((3, 3), dtype=int), (0, 2), (2, 0))
    p = perturb(base, 100 * 7 / 9, seed=seed)
    assert set(p.perturbed) == {(x, y) for x in range(3) for y in range(3)} - {(0, 2), (2, 0)}
    assert p.levels[2, 0] == 0 and p.levels[0, 2] == 0
    with pytest.raises(HopperError, match="cannot perturb 8 cells of a map with 7 free cells"):
        perturb(base, 100 * 8 / 9, seed=seed)


def test_perturbation_count_signs_default_seed_and_range():
    base = Terrain(np.zeros((10, 10), dtype=int), (0, 0), (9, 9))
    p = perturb(base, 60, seed=5)
    assert len(p.perturbed) == 60  # round(60 % of 100 cells)
    diff = p.levels - base.levels
    assert set(np.unique(diff).tolist()) == {-1, 0, 1}  # both signs, drawn per cell
    # pinned draw (numpy's Generator stream): the experiments' perturbed maps are such draws
    assert ((diff == 1).sum(), (diff == -1).sum()) == (31, 29)
    assert diff[0].tolist() == [0, 1, 1, 1, 0, 1, -1, 1, 0, -1]
    scale = np.full((10, 10), 2.0)
    alt = np.arange(100.0).reshape(10, 10)
    site = object()  # where a map lies on a real body (terrain=body)
    q = perturb(Terrain(base.levels, (0, 0), (9, 9), name="m", altitude=alt, cost_scale=scale, site=site), 60, seed=5)
    assert q.altitude is alt and np.array_equal(q.cost_scale, scale) and q.name == "m+60%" and q.site is site
    assert perturb(base, 60).perturbed == perturb(base, 60, seed=0).perturbed  # the default seed is 0
    assert p.name == "terrain+60%" and (p.start, p.goal) == (base.start, base.goal)
    with pytest.raises(HopperError, match=r"^cannot perturb 100 cells of a map with 98 free cells$"):
        perturb(base, 100)  # 100 % is a valid percent; the start and goal are what make it impossible
    for bad in (-0.5, 100.5):
        with pytest.raises(HopperError, match=rf"^perturbation percent must be in \[0, 100\], got {bad}$"):
            perturb(base, bad)


def test_make_terrain_applies_perturbation():
    t = make_terrain({"_target_": "hopper_rl.terrain.surface_b", "perturb": {"percent": 2, "seed": 0}})
    assert len(t.perturbed) == 18


def test_csv_and_npy_round_trip(tmp_path):
    levels = np.array([[0, 1, -2], [3, 0, 1]])
    save_csv(levels, tmp_path / "m.csv")
    assert load_levels(tmp_path / "m.csv").tolist() == levels.tolist()
    np.save(tmp_path / "m.npy", levels)
    assert load_levels(tmp_path / "m.npy").tolist() == levels.tolist()
    # line i is row y = i, column j is x = j
    t = Terrain(load_levels(tmp_path / "m.csv"), (0, 0), (2, 1))
    assert t.level((2, 0)) == -2 and t.level((0, 1)) == 3


@pytest.mark.parametrize(
    "content,message",
    [
        ("0,1\n0\n", "ragged"),
        ("0,1\n0,x\n", "not an integer"),
        ("0,1.5\n0,0\n", "not an integer"),
        ("0,nan\n0,0\n", "nan"),
        ("", "empty"),
        ("\n\n", "empty"),
    ],
)
def test_bad_csv(tmp_path, content, message):
    f = tmp_path / "bad.csv"
    f.write_text(content)
    with pytest.raises(HopperError, match=message):
        load_levels(f)


def test_bad_npy_and_missing(tmp_path):
    np.save(tmp_path / "nan.npy", np.array([[0.0, np.nan]]))
    with pytest.raises(HopperError, match="NaN"):
        load_levels(tmp_path / "nan.npy")
    np.save(tmp_path / "flat.npy", np.array([1, 2, 3]))
    with pytest.raises(HopperError, match="2-D"):
        load_levels(tmp_path / "flat.npy")
    with pytest.raises(HopperError, match="not found"):
        load_levels(tmp_path / "missing.csv")


@pytest.mark.parametrize(
    "start,goal,message",
    [((0, 0), (0, 0), "same cell"), ((5, 0), (0, 1), "off the"), ((0, -1), (0, 1), "off the"),
     ((0, 0), (1, 2), "off the")],
)
def test_bad_start_goal(start, goal, message):
    with pytest.raises(HopperError, match=message):
        Terrain(np.zeros((2, 2), dtype=int), start, goal)
