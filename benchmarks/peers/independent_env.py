"""One hopping rover as a Gymnasium environment, written independently of ``hopper_rl.env``.

A peer baseline run on :mod:`benchmarks.peers.gym_env` learns from our own transition tables, so a
bug in those tables would be shared by our agents and the peer alike. This module re-implements
the MDP from the paper's rules instead (Jiang et al. 2020, §2.2 and Table 1) and imports nothing
from ``hopper_rl.env``; ``tests/test_peer_env.py`` then holds the two implementations against each
other and against the oracle's path energies. It reads only a map (level grid, start, goal) from
a :class:`hopper_rl.terrain.Terrain`: maps are inputs, not rules.

The rules, as this module reads the paper:

- Four actions, one cell each. Action order (a convention both implementations must share for
  the cross-check): 0 = up (row ``y - 1``), 1 = down (``y + 1``), 2 = left (``x - 1``),
  3 = right (``x + 1``). Cells are ``(x, y)``; the grid is indexed ``levels[y, x]``.
- A move to a cell of the same level is a walk, one level lower a roll, one level higher a hop.
  A level difference of more than one either way is hazardous: the rover ends in that cell and
  the episode terminates.
- Entering the goal by a walk, roll or hop terminates the episode and earns the goal reward on
  top of that move's reward.
- A move off the map is blocked: the rover stays where it is and the step costs what a walk costs.
- Rewards (Table 1, the values the paper's experiments use): walk 0, roll -0.05, hop -0.1,
  goal +10, hazard -5.
- An episode is cut (``truncated``, not ``terminated``) after ``max_steps`` moves (1000).
- Observation ``vertices``: the current cell's four corners ``(x, y), (x+1, y), (x, y+1),
  (x+1, y+1)``, x scaled by ``2 x / W - 1`` and y by ``2 y / H - 1`` so the map spans [-1, 1]:
  8 numbers (§3.2: "the four vertex coordinates of the current square").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hopper_rl.errors import HopperError
from hopper_rl.terrain import Terrain

# (dx, dy) per action: up, down, left, right.
MOVES: tuple[tuple[int, int], ...] = ((0, -1), (0, 1), (-1, 0), (1, 0))
MOVE_NAMES = ("walk", "roll", "hop", "hazard", "blocked")


@dataclass(frozen=True)
class PaperRewards:
    """Table 1's rewards as the paper's experiments set them."""

    walk: float = 0.0
    roll: float = -0.05
    hop: float = -0.1
    goal: float = 10.0
    hazard: float = -5.0


@dataclass(frozen=True)
class Outcome:
    """What one move does: where the rover ends, the reward, whether the episode ends."""

    cell: tuple[int, int]
    reward: float
    terminated: bool
    reached_goal: bool
    move: str  # one of MOVE_NAMES


def paper_step(
    levels: np.ndarray,
    cell: tuple[int, int],
    action: int,
    goal: tuple[int, int],
    rewards: PaperRewards = PaperRewards(),
) -> Outcome:
    """The §2.2 rules for one rover at ``cell`` taking ``action`` (see the module docstring)."""
    height, width = levels.shape
    x, y = cell
    dx, dy = MOVES[action]
    tx, ty = x + dx, y + dy
    if tx < 0 or ty < 0 or tx >= width or ty >= height:
        return Outcome((x, y), rewards.walk, False, False, "blocked")
    rise = int(levels[ty, tx]) - int(levels[y, x])
    if abs(rise) > 1:
        return Outcome((tx, ty), rewards.hazard, True, False, "hazard")
    move = "walk" if rise == 0 else ("hop" if rise == 1 else "roll")
    reward = {"walk": rewards.walk, "roll": rewards.roll, "hop": rewards.hop}[move]
    if (tx, ty) == (goal[0], goal[1]):
        return Outcome((tx, ty), reward + rewards.goal, True, True, move)
    return Outcome((tx, ty), reward, False, False, move)


def vertices(cell: tuple[int, int], width: int, height: int) -> np.ndarray:
    """The 8-number ``vertices`` observation of ``cell`` on a ``width`` x ``height`` map."""
    x, y = cell
    out: list[float] = []
    for cx, cy in ((x, y), (x + 1, y), (x, y + 1), (x + 1, y + 1)):
        out += [2.0 * cx / width - 1.0, 2.0 * cy / height - 1.0]
    return np.array(out, dtype=np.float32)


class IndependentHopperEnv(gym.Env[np.ndarray, np.int64]):
    """A single rover from ``terrain.start`` to ``terrain.goal`` under :func:`paper_step`.

    ``reset(options={"cell": (x, y)})`` places the rover anywhere (tests replay every transition
    that way). ``info`` carries ``cell`` ([x, y]), ``state`` (flat index ``y * W + x``) and, after
    a step, ``reached_goal`` and ``move``.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, terrain: Terrain, max_steps: int = 1000, rewards: PaperRewards = PaperRewards()) -> None:
        if max_steps < 1:
            raise HopperError(f"max_steps must be >= 1, got {max_steps}")
        if terrain.cost_scale is not None:
            # The paper's costs are constant per move kind; a gravity-scaled map is another MDP.
            raise HopperError(f"terrain {terrain.name!r} scales move costs; the independent env has the paper's")
        self.terrain = terrain
        self.levels = np.array(terrain.levels, dtype=np.int64)
        self.height, self.width = self.levels.shape
        self.start = (int(terrain.start[0]), int(terrain.start[1]))
        self.goal = (int(terrain.goal[0]), int(terrain.goal[1]))
        self.rewards = rewards
        self.max_steps = int(max_steps)
        self.observation_space = spaces.Box(low=-1.0, high=1.0, shape=(8,), dtype=np.float32)
        self.action_space = spaces.Discrete(len(MOVES))
        # Every cell's observation, row y * W + x: one batched forward pass scores a greedy policy.
        self.obs_table = np.stack(
            [vertices((s % self.width, s // self.width), self.width, self.height) for s in range(self.levels.size)]
        )
        self.cell = self.start
        self.steps = 0

    def _info(self) -> dict[str, Any]:
        x, y = self.cell
        return {"cell": [x, y], "state": y * self.width + x}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        cell = self.start
        if options and "cell" in options:
            x, y = (int(v) for v in options["cell"])
            if not (0 <= x < self.width and 0 <= y < self.height):
                raise HopperError(f"cell [{x}, {y}] is off the {self.width} x {self.height} map")
            cell = (x, y)
        self.cell = cell
        self.steps = 0
        return vertices(self.cell, self.width, self.height), self._info()

    def step(self, action: int | np.integer) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = int(action)
        if not 0 <= a < len(MOVES):
            raise HopperError(f"action must be in 0..{len(MOVES) - 1}, got {action!r}")
        out = paper_step(self.levels, self.cell, a, self.goal, self.rewards)
        self.cell = out.cell
        self.steps += 1
        truncated = self.steps >= self.max_steps and not out.terminated
        info = self._info()
        info["reached_goal"] = out.reached_goal
        info["move"] = out.move
        return vertices(self.cell, self.width, self.height), float(out.reward), out.terminated, truncated, info
