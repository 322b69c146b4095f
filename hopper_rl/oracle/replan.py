"""The exact planner for every cell at once, and replanning on a map that turns out to be wrong.

- :func:`cost_to_go`: the lexicographic (energy, steps) optimum from *every* cell to the goal, by one
  Dijkstra run backwards from the goal over feasible moves (the same moves, costs, rounding and tie
  rule as :func:`~hopper_rl.oracle.min_energy_path`, which plans from the start only).
- :func:`optimal_q`: ``Q*(s, a)`` for the min-energy objective in reward units (γ = 1): a feasible
  move is worth its reward plus the goal reward minus the energy still to spend from where it lands;
  a hazard is worth the hazard reward; a blocked move stays at a walk's reward. These are the
  targets a planner network is trained on.
- :func:`goal_reachable`: the oracle's verdict that a start/goal pair is a usable task.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from hopper_rl.env.rules import NUM_ACTIONS, MoveKind, Rewards
from hopper_rl.oracle.graph import Model, build_model
from hopper_rl.oracle.min_energy import ENERGY_DECIMALS
from hopper_rl.terrain import Terrain


@dataclass(frozen=True)
class CostToGo:
    energy: np.ndarray  # (S,) min energy from each cell to the goal; inf where unreachable
    steps: np.ndarray  # (S,) fewest steps among the min-energy paths; -1 where unreachable

    @property
    def reachable(self) -> np.ndarray:
        return np.isfinite(self.energy)


def _feasible_mask(model: Model) -> np.ndarray:
    return ~np.isin(model.kind, (int(MoveKind.HAZARD), int(MoveKind.BLOCKED)))


def cost_to_go(model: Model) -> CostToGo:
    """Backward Dijkstra from the goal with keys ``(energy rounded to 9 decimals, steps)``."""
    n = model.next_state.shape[0]
    goal = model.terrain.index(model.terrain.goal)
    feasible = _feasible_mask(model)
    cost = np.zeros(model.kind.shape)
    for kind in (MoveKind.WALK, MoveKind.ROLL, MoveKind.HOP):
        cost[model.kind == int(kind)] = -model.rewards.of(kind)
    into: list[list[tuple[int, float]]] = [[] for _ in range(n)]
    for s, a in zip(*np.nonzero(feasible), strict=True):
        if s != goal:  # the goal is terminal: no path leaves it
            into[int(model.next_state[s, a])].append((int(s), float(cost[s, a])))
    energy = np.full(n, np.inf)
    steps = np.full(n, -1, dtype=np.int64)
    best: dict[int, tuple[float, int]] = {goal: (0.0, 0)}
    heap = [(0.0, 0, goal)]
    while heap:
        e, k, m = heapq.heappop(heap)
        if np.isfinite(energy[m]):
            continue
        energy[m], steps[m] = e, k
        for s, c in into[m]:
            key = (round(e + c, ENERGY_DECIMALS), k + 1)
            if not np.isfinite(energy[s]) and (s not in best or key < best[s]):
                best[s] = key
                heapq.heappush(heap, (key[0], key[1], s))
    return CostToGo(energy, steps)


def optimal_q(model: Model, ctg: CostToGo | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(Q*, defined)``: Q* (S, 4) in reward units and where it is defined.

    Defined for hazards, for blocked moves from a cell that reaches the goal, and for feasible moves
    between cells that reach it (a move into a dead end has no finite min-energy value).
    """
    ctg = ctg or cost_to_go(model)
    r = model.rewards
    value = r.goal - ctg.energy  # -inf where unreachable
    goal = model.terrain.index(model.terrain.goal)
    value[goal] = r.goal  # entering the goal earns the goal reward, then nothing
    nxt = model.next_state
    kind = model.kind
    feasible = _feasible_mask(model)
    move_r = np.where(kind == int(MoveKind.ROLL), r.roll, np.where(kind == int(MoveKind.HOP), r.hop, r.walk))
    q = np.where(feasible, move_r + value[nxt], 0.0)
    here = np.repeat(np.arange(nxt.shape[0])[:, None], NUM_ACTIONS, axis=1)
    blocked = kind == int(MoveKind.BLOCKED)
    q = np.where(blocked, r.walk + value[here], q)
    hazard = kind == int(MoveKind.HAZARD)
    q = np.where(hazard, r.hazard, q)
    reach = ctg.reachable
    defined = hazard | (blocked & reach[here]) | (feasible & reach[nxt] & reach[here])
    defined[goal] = False
    return np.where(defined, q, 0.0), defined


def goal_reachable(terrain: Terrain, rewards: Rewards = Rewards(), off_map: str = "blocked") -> bool:
    """The oracle's acceptance of a task: the goal can be reached from the start."""
    ctg = cost_to_go(build_model(terrain, rewards, off_map))
    return bool(ctg.reachable[terrain.index(terrain.start)])
