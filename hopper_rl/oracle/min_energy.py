"""Minimum-energy path: Dijkstra over feasible moves, ties broken by fewest steps."""

from __future__ import annotations

import heapq
from dataclasses import dataclass

from hopper_rl.env.rules import NUM_ACTIONS, MoveKind
from hopper_rl.oracle.graph import Model, feasible, move_between
from hopper_rl.terrain import Cell

ENERGY_DECIMALS = 9  # energies are sums of a few decimal costs: compare them rounded


@dataclass(frozen=True)
class MinEnergyPath:
    energy: float
    steps: int
    path: list[Cell]  # start to goal inclusive
    moves: dict[str, int]  # how many walks, rolls and hops


def _cost(model: Model, s: int, a: int) -> float:
    kind = MoveKind(model.kind[s, a])
    if model.cost_scale is not None:  # the same product as rules.move's scaled reward
        return -(model.rewards.of(kind) * model.cost_scale[s, a])
    return -model.rewards.of(kind)


def reachable_states(model: Model) -> set[int]:
    """States reachable from the start by feasible moves (not passing through the goal)."""
    t = model.terrain
    start, goal = t.index(t.start), t.index(t.goal)
    seen, stack = {start}, [start]
    while stack:
        s = stack.pop()
        if s == goal:
            continue
        for a in range(NUM_ACTIONS):
            if feasible(model, s, a):
                n = int(model.next_state[s, a])
                if n not in seen:
                    seen.add(n)
                    stack.append(n)
    return seen


def min_energy_path(model: Model) -> MinEnergyPath | None:
    """The lexicographic (energy, steps) optimum from start to goal, or ``None`` if unreachable.

    Among equal (energy, steps) the first found in action order wins, so the answer is
    deterministic.
    """
    t = model.terrain
    start, goal = t.index(t.start), t.index(t.goal)
    best: dict[int, tuple[float, int]] = {start: (0.0, 0)}
    parent: dict[int, int] = {}
    heap: list[tuple[float, int, int]] = [(0.0, 0, start)]
    done: set[int] = set()
    while heap:
        energy, steps, s = heapq.heappop(heap)
        if s in done:
            continue
        done.add(s)
        if s == goal:
            break
        for a in range(NUM_ACTIONS):
            if not feasible(model, s, a):
                continue
            n = int(model.next_state[s, a])
            key = (round(energy + _cost(model, s, a), ENERGY_DECIMALS), steps + 1)
            if n not in best or key < best[n]:
                best[n] = key
                parent[n] = s
                heapq.heappush(heap, (key[0], key[1], n))
    if goal not in done:
        return None
    path = [goal]
    while path[-1] != start:
        path.append(parent[path[-1]])
    path.reverse()
    counts = {"walk": 0, "roll": 0, "hop": 0}
    for s, n in zip(path, path[1:], strict=False):
        a = move_between(model, s, n)
        counts[MoveKind(model.kind[s, a]).name.lower()] += 1
    energy, steps = best[goal]
    return MinEnergyPath(float(energy), int(steps), [t.cell(s) for s in path], counts)
