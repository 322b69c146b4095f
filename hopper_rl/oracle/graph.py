"""The oracle's own view of the MDP, built cell by cell from :func:`hopper_rl.env.rules.move`
(deliberately not from the vectorised table the environment uses, so tests can hold the two
against each other)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hopper_rl.env.rules import NUM_ACTIONS, MoveKind, Rewards, check_off_map, move, move_cost_scale
from hopper_rl.terrain import Terrain


@dataclass(frozen=True)
class Model:
    terrain: Terrain
    rewards: Rewards
    off_map: str
    next_state: np.ndarray  # (S, 4)
    reward: np.ndarray  # (S, 4)
    terminal: np.ndarray  # (S, 4)
    reached_goal: np.ndarray  # (S, 4)
    kind: np.ndarray  # (S, 4)
    # (S, 4) factor on each move's own cost when the terrain has a cost_scale (gravity); else None
    cost_scale: np.ndarray | None = None


def build_model(terrain: Terrain, rewards: Rewards = Rewards(), off_map: str = "blocked") -> Model:
    check_off_map(off_map)
    n = terrain.levels.size
    arrays = {
        "next_state": np.zeros((n, NUM_ACTIONS), np.int64),
        "reward": np.zeros((n, NUM_ACTIONS)),
        "terminal": np.zeros((n, NUM_ACTIONS), bool),
        "reached_goal": np.zeros((n, NUM_ACTIONS), bool),
        "kind": np.zeros((n, NUM_ACTIONS), np.int64),
    }
    for s in range(n):
        cell = terrain.cell(s)
        for a in range(NUM_ACTIONS):
            step = move(terrain.levels, cell, a, terrain.goal, rewards, off_map, terrain.cost_scale)
            arrays["next_state"][s, a] = terrain.index(step.cell)
            arrays["reward"][s, a] = step.reward
            arrays["terminal"][s, a] = step.terminal
            arrays["reached_goal"][s, a] = step.reached_goal
            arrays["kind"][s, a] = int(step.kind)
    scale = None
    if terrain.cost_scale is not None:
        scale = np.array([[move_cost_scale(terrain.cost_scale, terrain.cell(s), terrain.cell(int(nxt)))
                           for nxt in arrays["next_state"][s]] for s in range(n)])
    return Model(terrain, rewards, off_map, **arrays, cost_scale=scale)


def feasible(model: Model, s: int, a: int) -> bool:
    """A move a min-energy path may use: onto the map and not hazardous."""
    return model.kind[s, a] not in (MoveKind.HAZARD, MoveKind.BLOCKED)


def move_between(model: Model, s: int, n: int) -> int | None:
    """The first feasible action taking state ``s`` to its neighbour ``n``, if any."""
    return next((a for a in range(NUM_ACTIONS) if model.next_state[s, a] == n and feasible(model, s, a)), None)
