"""A recording with the shape of a training run, without training (fast; no torch).

Episode metrics follow plausible learning curves, trajectories are noisy walks towards the goal and
the greedy path at the last evaluation is the oracle's path, so a screenshot shows every layer.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from hopper_rl.oracle import solve
from hopper_rl.record import make_recorder
from hopper_rl.terrain.generators import discrete, perturb
from hopper_rl.terrain.level_map import Cell, Terrain


def _walk(terrain: Terrain, rng: np.random.Generator, steps: int) -> list[Cell]:
    x, y = terrain.start
    gx, gy = terrain.goal
    cells = [(x, y)]
    for _ in range(steps):
        if rng.random() < 0.6:  # drift towards the goal
            x += int(np.sign(gx - x)) if rng.random() < 0.5 else 0
            y += int(np.sign(gy - y)) if x == cells[-1][0] else 0
        else:
            x += int(rng.integers(-1, 2))
            y += int(rng.integers(-1, 2))
        x = min(max(x, 0), terrain.width - 1)
        y = min(max(y, 0), terrain.height - 1)
        cells.append((x, y))
        if (x, y) == terrain.goal:
            break
    return cells


def fake_terrain(seed: int = 0) -> Terrain:
    return perturb(discrete(), 2.0, seed=seed)


def fake_run(run_dir: pathlib.Path, run_name: str = "fake", episodes: int = 2000, seed: int = 0,
             trajectory_every: int = 50) -> pathlib.Path:
    terrain = fake_terrain(seed)
    path = solve(terrain).min_energy.path
    rng = np.random.default_rng(seed)
    rec = make_recorder({"mode": "save", "trajectory_every": trajectory_every, "flush_every": 500},
                        run_dir, run_name)
    rec.start(terrain, path)
    frames = 0
    rows: list[dict] = []
    for ep in range(episodes):
        progress = ep / max(1, episodes - 1)
        steps = int(max(len(path), 400 * math.exp(-5 * progress) + len(path) + rng.normal(0, 8)))
        frames += steps
        success = rng.random() < min(0.98, 0.1 + progress * 1.2)
        rows.append({
            "episode": ep, "frames": frames, "steps": steps,
            "return": (10.0 if success else -5.0) - 0.05 * steps + rng.normal(0, 0.3),
            "success": success, "epsilon": max(0.05, 1.0 - 1.5 * progress),
            "loss": math.nan if ep < 20 else 0.5 * math.exp(-3 * progress) + abs(rng.normal(0, 0.05)),
            "qtarget": 8.0 * (1 - math.exp(-4 * progress)) + rng.normal(0, 0.2),
        })
        if ep % trajectory_every == 0:
            rec.log_trajectory(ep, frames, _walk(terrain, rng, steps))
        if len(rows) == 100:
            rec.log_episodes(rows)
            rows = []
        if ep % 500 == 499:
            greedy = path if ep >= episodes // 2 else _walk(terrain, rng, 60)
            reached = greedy[-1] == terrain.goal
            rec.log_greedy(ep, frames, greedy, reached, float(len(greedy)) * 0.05 if reached else None)
    rec.log_episodes(rows)
    rec.close()
    return run_dir / "recording.rrd"


if __name__ == "__main__":
    import sys

    print(fake_run(pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "/tmp/fake_run")))
