"""A distribution of terrains for pre-training a planner that must work on maps it never saw.

Every draw is a :class:`~hopper_rl.terrain.Terrain` (level map, start, goal) from one of these
families, 16-40 cells a side (non-square included):

- ``discrete``: the project's plateau generator (:func:`~hopper_rl.terrain.discrete`) with a random
  seed and plateau count;
- ``hills``: smooth analytic surfaces in the style of A and B (random Gaussian bumps and sine
  swells), converted by §2.1 with a random bouncing height;
- ``craters``: a gentle base with bowls (floor 1-3 levels down) and raised rims;
- ``terraces``: a staircase along a random direction, with random step widths and occasional
  two-level steps (cliffs);
- ``canyons``: a meandering channel cut 2-4 levels deep, with ramps (one level a cell) in places;
- ``walls``: straight walls 3 levels high with 1-3 gaps each, on a gentle base.

Any family may then be perturbed (§4.2.2, :func:`~hopper_rl.terrain.perturb`, 1-5 %).

Two splits are drawn from disjoint seed streams (``numpy.random.SeedSequence([seed, split, i])``),
and the training split additionally refuses any level map that is in the test split or is one of
the paper's maps (fingerprints of the level grid), so a test map is never a training map.

Whether a start/goal pair is usable (the goal reachable from the start) is the oracle's call; the
oracle sits above this layer, so the caller passes it in as ``accept``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from hopper_rl.errors import HopperError
from hopper_rl.terrain.conversion import distances_to_levels
from hopper_rl.terrain.generators import BODY_RADIUS, discrete, perturb, surface_a, surface_b
from hopper_rl.terrain.level_map import Terrain

FAMILIES = ("discrete", "hills", "craters", "terraces", "canyons", "walls")
SPLITS = {"train": 0, "test": 1}


def fingerprint(levels: np.ndarray) -> str:
    """A stable identity of a level grid (shape and values)."""
    levels = np.ascontiguousarray(levels, dtype=np.int64)
    return hashlib.sha1(repr(levels.shape).encode() + levels.tobytes()).hexdigest()


def paper_fingerprints() -> set[str]:
    """The paper's maps at their published size, which training must never see."""
    maps = [discrete(), surface_a(), surface_b()]
    maps += [perturb(surface_b(), p, 2020) for p in (1, 2, 3, 4)]
    return {fingerprint(t.levels) for t in maps}


# -- families ------------------------------------------------------------------------------------
def _unit(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    return np.meshgrid((np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h)


def _hills(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    u, v = _unit(h, w)
    relief = np.zeros((h, w))
    for _ in range(int(rng.integers(2, 7))):
        cu, cv = rng.uniform(0.05, 0.95, 2)
        amp = rng.uniform(1.0, 3.5) * rng.choice([-1, 1, 1])
        sigma = rng.uniform(0.05, 0.15)
        relief += amp * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2 * sigma**2))
    for _ in range(int(rng.integers(0, 3))):
        a, fu, fv, p = rng.uniform(0.1, 0.5), rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5), rng.uniform(0, 6.3)
        relief += a * np.sin(2 * np.pi * (fu * u + fv * v) + p)
    scale = rng.uniform(0.6, 1.4)
    levels, _ = distances_to_levels(BODY_RADIUS + scale * relief, float(rng.uniform(0.25, 0.45)))
    return levels


def _craters(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    levels = _hills(rng, h, w) // 2  # a gentler base
    yy, xx = np.mgrid[0:h, 0:w]
    for _ in range(int(rng.integers(1, 5))):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        radius = rng.uniform(2.5, max(3.0, min(h, w) / 4))
        depth = int(rng.integers(1, 4))
        r = np.hypot(xx - cx, yy - cy)
        # floor steps down one level per ring: a wall of `depth` levels is crossed by rolling in
        bowl = np.clip(np.ceil((radius - r) / max(1.0, radius / (depth + 1))), 0, depth).astype(np.int64)
        rim = ((r >= radius) & (r < radius + rng.uniform(1.0, 2.0))).astype(np.int64)
        levels = levels - bowl + rim * int(rng.integers(0, 2))
    return levels


def _terraces(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    angle = rng.uniform(0, 2 * np.pi)
    t = np.cos(angle) * xx + np.sin(angle) * yy
    t = t - t.min()
    edges = np.cumsum(rng.integers(2, 7, size=int(t.max()) + 2))
    step = np.searchsorted(edges, t, side="right")
    heights = np.cumsum(rng.choice([1, 1, 1, 2, 0], size=int(step.max()) + 1))
    return heights[step].astype(np.int64)


def _canyons(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    levels = _hills(rng, h, w) // 3
    for _ in range(int(rng.integers(1, 3))):
        depth = int(rng.integers(2, 5))
        width = int(rng.integers(1, 4))
        horizontal = bool(rng.integers(0, 2))
        n, m = (w, h) if horizontal else (h, w)
        centre = float(rng.uniform(0.2, 0.8) * m)
        cut = np.zeros((h, w), dtype=np.int64)
        for i in range(n):
            centre = float(np.clip(centre + rng.normal(0, 0.8), 1, m - 2))
            lo, hi = int(centre) - width // 2, int(centre) - width // 2 + width
            for j in range(max(0, lo), min(m, hi)):
                if horizontal:
                    cut[j, i] = depth
                else:
                    cut[i, j] = depth
        # ramps: a few places where the canyon side descends one level per cell
        for _ in range(int(rng.integers(0, 4))):
            y0, x0 = int(rng.integers(0, h)), int(rng.integers(0, w))
            for k in range(depth + 1):
                yy, xx = (y0, min(w - 1, x0 + k)) if not horizontal else (min(h - 1, y0 + k), x0)
                cut[yy, xx] = max(cut[yy, xx], k)
        levels = levels - cut
    return levels


def _gapped_wall(rng: np.random.Generator, n: int) -> np.ndarray:
    """A wall along a line of ``n`` cells: at least half its length, with 1-3 gaps of 1-2 cells."""
    wall = np.zeros(n, bool)
    a, b = sorted(int(v) for v in rng.integers(0, n + 1, size=2))
    wall[a : max(b, a + n // 2)] = True
    for _ in range(int(rng.integers(1, 4))):
        g = int(rng.integers(0, n))
        wall[g : g + int(rng.integers(1, 3))] = False
    return wall


def _walls(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    levels = _hills(rng, h, w) // 3
    for _ in range(int(rng.integers(1, 5))):
        if rng.integers(0, 2):  # a vertical wall (constant x)
            x = int(rng.integers(1, w - 1))
            levels[_gapped_wall(rng, h), x] += 3
        else:
            y = int(rng.integers(1, h - 1))
            levels[y, _gapped_wall(rng, w)] += 3
    return levels


def _discrete(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    t = discrete(h, w, start=(0, 0), goal=(w - 1, h - 1), seed=int(rng.integers(2**31)),
                 plateaus=int(rng.integers(6, 22)))
    return t.levels


GENERATORS: dict[str, Callable[[np.random.Generator, int, int], np.ndarray]] = {
    "discrete": _discrete, "hills": _hills, "craters": _craters,
    "terraces": _terraces, "canyons": _canyons, "walls": _walls,
}


@dataclass(frozen=True)
class Distribution:
    """Sizes, families and perturbation of the terrain distribution (``pretrain.yaml: terrains``)."""

    min_side: int = 16
    max_side: int = 40
    families: tuple[str, ...] = FAMILIES
    perturb_probability: float = 0.3
    perturb_max_percent: float = 5.0
    min_distance: int = 8  # Manhattan distance start -> goal, so that tasks are not trivial
    seed: int = 0

    def __post_init__(self) -> None:
        if not 2 <= self.min_side <= self.max_side:
            raise HopperError(f"terrains: need 2 <= min_side <= max_side, got {self.min_side}, {self.max_side}")
        unknown = [f for f in self.families if f not in GENERATORS]
        if unknown or not self.families:
            raise HopperError(f"terrains.families must be a non-empty subset of {FAMILIES}, got {list(self.families)}")
        object.__setattr__(self, "families", tuple(self.families))

    def rng(self, split: str, index: int) -> np.random.Generator:
        if split not in SPLITS:
            raise HopperError(f"split must be one of {tuple(SPLITS)}, got {split!r}")
        return np.random.default_rng(np.random.SeedSequence([self.seed, SPLITS[split], index]))

    def levels(self, rng: np.random.Generator, height: int | None = None, width: int | None = None,
               family: str | None = None) -> tuple[np.ndarray, str]:
        h = height or int(rng.integers(self.min_side, self.max_side + 1))
        w = width or int(rng.integers(self.min_side, self.max_side + 1))
        family = family or str(rng.choice(self.families))
        levels = GENERATORS[family](rng, h, w)
        name = f"{family}-{w}x{h}"
        if rng.uniform() < self.perturb_probability:
            pct = float(rng.uniform(1.0, self.perturb_max_percent))
            t = perturb(Terrain(levels, (0, 0), (w - 1, h - 1)), pct, int(rng.integers(2**31)))
            levels, name = t.levels, f"{name}+{pct:.1f}%"
        return levels, name

    def draw(self, split: str, index: int, accept: Callable[[Terrain], bool],
             height: int | None = None, width: int | None = None, family: str | None = None,
             exclude: Iterable[str] = (), tries: int = 200) -> Terrain:
        """Draw task ``index`` of ``split``: a map and a start/goal pair ``accept`` approves.

        Deterministic in ``(seed, split, index)`` and the size/family asked for. Maps whose
        fingerprint is in ``exclude`` are redrawn.
        """
        rng = self.rng(split, index)
        excluded = set(exclude)
        for _ in range(tries):
            levels, name = self.levels(rng, height, width, family)
            if fingerprint(levels) in excluded:
                continue
            h, w = levels.shape
            if h + w - 2 < self.min_distance:
                raise HopperError(f"a {w} x {h} map cannot hold start and goal {self.min_distance} apart")
            for _ in range(20):
                sx, gx = (int(v) for v in rng.integers(0, w, size=2))
                sy, gy = (int(v) for v in rng.integers(0, h, size=2))
                if abs(sx - gx) + abs(sy - gy) < self.min_distance:
                    continue
                terrain = Terrain(levels, (sx, sy), (gx, gy), name=name)
                if accept(terrain):
                    return terrain
        raise HopperError(f"no acceptable {split} task {index} in {tries} map draws")

    def split(self, split: str, count: int, accept: Callable[[Terrain], bool], start: int = 0,
              exclude: Iterable[str] = (), **kwargs) -> list[Terrain]:
        """Tasks ``start .. start + count - 1`` of ``split``."""
        excluded = set(exclude)
        return [self.draw(split, i, accept, exclude=excluded, **kwargs) for i in range(start, start + count)]


def generated(
    index: int,
    accept: Callable[[Terrain], bool],
    split: str = "test",
    height: int | None = 30,
    width: int | None = 30,
    family: str | None = None,
    seed: int = 0,
    start: Sequence[int] | None = None,
    goal: Sequence[int] | None = None,
) -> Terrain:
    """``terrain=generated``: task ``index`` of the distribution's ``split`` as one map to train on
    (maps none of the paper's experiments, nor any tuning, has seen: the repaired agent's check on
    maps it was not tuned on). ``accept`` is the config's (the oracle's reachability: this layer
    sits below the oracle, so Hydra passes it in). A given ``start``/``goal`` replaces the drawn
    one and is checked like any other map's when the run's inputs are prepared."""
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise HopperError(f"terrain.index must be an integer >= 0, got {index!r}")
    dist = Distribution(seed=seed) if family is None else Distribution(seed=seed, families=(family,))
    t = dist.draw(split, index, accept, height=height, width=width)
    return Terrain(t.levels, tuple(t.start if start is None else start), tuple(t.goal if goal is None else goal),
                   name=f"{split}{index}-{t.name}")
