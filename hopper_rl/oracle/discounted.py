"""The optimal discounted return (value iteration) for the configured rewards and γ, and the
greedy path it implies.

With γ < 1 and free walking the optimum may be never to go: wandering for ever is worth 0, which
beats a long trip whose costs come early. Then ``reaches_goal`` is false and no path is invented.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from hopper_rl.env.rules import NUM_ACTIONS
from hopper_rl.errors import HopperError
from hopper_rl.oracle.graph import Model
from hopper_rl.terrain import Cell

TOL = 1e-12


@dataclass(frozen=True)
class DiscountedSolution:
    value: float  # V*(start)
    reaches_goal: bool
    path: list[Cell] | None  # the greedy path start..goal, when it reaches the goal
    q: np.ndarray  # Q*(s, a), (S, 4)
    iterations: int

    @property
    def v(self) -> np.ndarray:
        return self.q.max(axis=1)


def value_iteration(model: Model, gamma: float, max_iterations: int | None = None) -> DiscountedSolution:
    if not 0 < gamma <= 1:
        raise HopperError(f"agent.gamma must be in (0, 1], got {gamma}")
    n = model.next_state.shape[0]
    goal = model.terrain.index(model.terrain.goal)
    cont = np.where(model.terminal, 0.0, gamma)
    v = np.zeros(n)
    # γ = 1 with step costs converges once wandering values sink to the hazard floor: allow many sweeps
    limit = max_iterations or 200_000
    for it in range(1, limit + 1):  # noqa: B007 (it is reported)
        q = model.reward + cont * v[model.next_state]
        new_v = q.max(axis=1)
        new_v[goal] = 0.0  # the goal is terminal: nobody acts there
        if np.max(np.abs(new_v - v)) <= TOL:
            v = new_v
            break
        v = new_v
    else:
        raise HopperError(f"value iteration did not converge in {limit} iterations (γ={gamma})")
    q = model.reward + cont * v[model.next_state]
    q[goal] = 0.0
    path = _greedy_path(model, q)
    start = model.terrain.index(model.terrain.start)
    return DiscountedSolution(float(q[start].max()), path is not None, path, q, it)


def _greedy_path(model: Model, q: np.ndarray) -> list[Cell] | None:
    """Follow optimal actions from the start; among equally valued ones take the fewest steps.

    Steps-to-goal under optimal actions only come from a backward BFS over the optimal-action
    graph, so value ties (γ = 1, or the zero-value wandering) never produce a loop.
    """
    t = model.terrain
    start, goal = t.index(t.start), t.index(t.goal)
    n = q.shape[0]
    optimal = q >= q.max(axis=1, keepdims=True) - 1e-9
    into: list[list[int]] = [[] for _ in range(n)]
    for s in range(n):
        for a in range(NUM_ACTIONS):
            if optimal[s, a] and model.reached_goal[s, a] or (
                optimal[s, a] and not model.terminal[s, a]
            ):
                into[int(model.next_state[s, a])].append(s)
    dist = np.full(n, -1)
    dist[goal] = 0
    queue = deque([goal])
    while queue:
        m = queue.popleft()
        for s in into[m]:
            if dist[s] < 0 and s != goal:
                dist[s] = dist[m] + 1
                queue.append(s)
    if dist[start] < 0:
        return None
    path, s = [start], start
    while s != goal:
        choices = [
            a for a in range(NUM_ACTIONS)
            if optimal[s, a] and dist[model.next_state[s, a]] == dist[s] - 1
            and (model.reached_goal[s, a] or not model.terminal[s, a])
        ]
        s = int(model.next_state[s, choices[0]])
        path.append(s)
    return [t.cell(s) for s in path]
