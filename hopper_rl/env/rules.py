"""The rover's rules (§2.2, Table 1), in two forms that tests hold against each other:

- :func:`move` — one rover, one action, plain Python: the readable definition the oracle uses;
- :func:`transition_table` — every (cell, action) at once with numpy, which the batched
  environment turns into tensors and indexes (a step is then three gathers).

Actions are one cell in the four directions. ``up`` is ``y - 1`` (towards row 0, the top of a
printed map), ``down`` is ``y + 1``, ``left`` is ``x - 1``, ``right`` is ``x + 1``.

Level change ``d = level(to) - level(from)``: ``0`` walk, ``-1`` roll, ``+1`` hop, ``|d| > 1``
hazard (terminal, the rover ends in the hazardous cell). Entering the goal by a feasible move is
terminal and earns the goal reward on top of the move's own reward. A move off the map is either
``blocked`` (the rover stays, the step costs what walking costs) or ``hazard`` (terminal, the rover
stays where it was), per ``off_map``.

A path's **energy** is minus the sum of its move rewards (0.05 per roll, 0.1 per hop by default).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from enum import IntEnum

import numpy as np

from hopper_rl.errors import HopperError

ACTION_NAMES = ("up", "down", "left", "right")
ACTION_DELTAS = ((0, -1), (0, 1), (-1, 0), (1, 0))  # (dx, dy)
NUM_ACTIONS = 4
OFF_MAP_MODES = ("blocked", "hazard")


class MoveKind(IntEnum):
    WALK = 0
    ROLL = 1
    HOP = 2
    HAZARD = 3
    BLOCKED = 4


@dataclass(frozen=True)
class Rewards:
    """Table 1's rewards. Move rewards must be ``<= 0`` so that energy is never negative."""

    walk: float = 0.0
    roll: float = -0.05
    hop: float = -0.1
    goal: float = 10.0
    hazard: float = -5.0

    def __post_init__(self) -> None:
        for name in ("walk", "roll", "hop"):
            if getattr(self, name) > 0:
                raise HopperError(
                    f"env.reward.{name} must be <= 0 (a move costs energy), got {getattr(self, name)}"
                )

    def of(self, kind: MoveKind) -> float:
        return {
            MoveKind.WALK: self.walk,
            MoveKind.ROLL: self.roll,
            MoveKind.HOP: self.hop,
            MoveKind.HAZARD: self.hazard,
            MoveKind.BLOCKED: self.walk,
        }[kind]

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def check_off_map(off_map: str) -> str:
    if off_map not in OFF_MAP_MODES:
        raise HopperError(f"env.off_map must be one of {OFF_MAP_MODES}, got {off_map!r}")
    return off_map


def classify(d_level: int) -> MoveKind:
    if d_level == 0:
        return MoveKind.WALK
    if d_level == -1:
        return MoveKind.ROLL
    if d_level == 1:
        return MoveKind.HOP
    return MoveKind.HAZARD


@dataclass(frozen=True)
class Step:
    cell: tuple[int, int]
    kind: MoveKind
    reward: float
    terminal: bool
    reached_goal: bool


def move(
    levels: np.ndarray,
    cell: tuple[int, int],
    action: int,
    goal: tuple[int, int],
    rewards: Rewards = Rewards(),
    off_map: str = "blocked",
    cost_scale: np.ndarray | None = None,
) -> Step:
    """One rover's transition from ``cell`` under ``action``.

    ``cost_scale`` (optional, per cell, see :func:`move_cost_scale`) scales the move's own
    walk/roll/hop reward; hazard and goal rewards are never scaled.
    """
    h, w = levels.shape
    x, y = cell
    dx, dy = ACTION_DELTAS[action]
    nx, ny = x + dx, y + dy
    if not (0 <= nx < w and 0 <= ny < h):
        if off_map == "hazard":
            return Step(cell, MoveKind.HAZARD, rewards.hazard, True, False)
        return Step(cell, MoveKind.BLOCKED, _scaled(rewards.walk, cost_scale, cell, cell), False, False)
    kind = classify(int(levels[ny, nx]) - int(levels[y, x]))
    if kind == MoveKind.HAZARD:
        return Step((nx, ny), kind, rewards.hazard, True, False)
    own = _scaled(rewards.of(kind), cost_scale, cell, (nx, ny))
    if (nx, ny) == tuple(goal):
        return Step((nx, ny), kind, own + rewards.goal, True, True)
    return Step((nx, ny), kind, own, False, False)


def move_cost_scale(cost_scale: np.ndarray, cell: tuple[int, int], to: tuple[int, int]) -> float:
    """The factor on a move's cost from ``cell`` to ``to`` (the same cell for a blocked move):
    the mean of the two cells' factors, e.g. the local surface gravity along the move."""
    return 0.5 * (float(cost_scale[cell[1], cell[0]]) + float(cost_scale[to[1], to[0]]))


def _scaled(reward: float, cost_scale: np.ndarray | None, cell: tuple[int, int], to: tuple[int, int]) -> float:
    # None keeps the paper's constant costs bit for bit (no multiplication at all).
    return reward if cost_scale is None else reward * move_cost_scale(cost_scale, cell, to)


@dataclass(frozen=True)
class TransitionTable:
    """All transitions, indexed ``[state, action]`` with ``state = y * W + x``."""

    next_state: np.ndarray  # int64 (S, 4)
    reward: np.ndarray  # float64 (S, 4)
    terminal: np.ndarray  # bool (S, 4)
    reached_goal: np.ndarray  # bool (S, 4)
    kind: np.ndarray  # int64 (S, 4), MoveKind values


def transition_table(
    levels: np.ndarray,
    goal: tuple[int, int],
    rewards: Rewards = Rewards(),
    off_map: str = "blocked",
    cost_scale: np.ndarray | None = None,
) -> TransitionTable:
    """Vectorised :func:`move` for every cell and action (``cost_scale`` as there)."""
    check_off_map(off_map)
    levels = np.asarray(levels, dtype=np.int64)
    h, w = levels.shape
    ys, xs = np.divmod(np.arange(h * w), w)
    deltas = np.array(ACTION_DELTAS)
    nx = xs[:, None] + deltas[None, :, 0]
    ny = ys[:, None] + deltas[None, :, 1]
    inside = (nx >= 0) & (nx < w) & (ny >= 0) & (ny < h)
    here = ys[:, None] * w + xs[:, None]
    there = np.where(inside, ny.clip(0, h - 1) * w + nx.clip(0, w - 1), here)
    flat = levels.reshape(-1)
    d = flat[there] - flat[here]
    kind = np.select(
        [~inside, np.abs(d) > 1, d == 0, d == -1, d == 1],
        [MoveKind.BLOCKED, MoveKind.HAZARD, MoveKind.WALK, MoveKind.ROLL, MoveKind.HOP],
    ).astype(np.int64)
    move_reward = np.array([rewards.of(k) for k in MoveKind])[kind]
    if cost_scale is not None:
        cs = np.asarray(cost_scale, dtype=np.float64).reshape(-1)
        move_reward = np.where(kind == MoveKind.HAZARD, move_reward, move_reward * (0.5 * (cs[here] + cs[there])))
    goal_index = goal[1] * w + goal[0]
    hazard = kind == MoveKind.HAZARD
    if off_map == "hazard":
        hazard = hazard | ~inside
        kind = np.where(~inside, MoveKind.HAZARD, kind)
        move_reward = np.where(~inside, rewards.hazard, move_reward)
    reached = (there == goal_index) & ~hazard & inside
    reward = move_reward + np.where(reached, rewards.goal, 0.0)
    return TransitionTable(
        next_state=there.astype(np.int64),
        reward=reward.astype(np.float64),
        terminal=hazard | reached,
        reached_goal=reached,
        kind=kind,
    )
