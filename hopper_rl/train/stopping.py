"""A sound stopping rule for tabular agents (``eval.stop_rule=fixed_point``, used by agent=tabular).

The older rule ("the greedy path and the start's value did not change for k evaluations") can fire
while a better route's values are still travelling back from the goal: on a 40 x 25 terraced map it
stopped two seeds of agent=tabular on a path of energy 1.25 while the optimum was 1.10. A path that
stays put says nothing about values that have not arrived yet.

This rule stops only on evidence that no better route exists among everything the agent could
still learn, read off the agent's own experience (never the oracle):

1. **Coverage.** :class:`TransitionModel` records, for each (cell, action) the rovers tried, the
   next cell, the learning reward and whether the move ended the episode. Starting from the
   mission's start cell, the cells reachable through tried, non-terminal moves must have *every*
   action tried: then the agent knows the whole part of the MDP that a path from the start can
   enter. (Rovers that start anywhere, agent=tabular's exploring starts, are only a way to get there:
   a cell that the start cannot reach, say one walled in by cliffs, never holds the stop up.)
2. **Fixed point.** The Q table is a fixed point of the Bellman optimality backup over those
   transitions: ``|Q(s,a) − (r + γ (1 − terminated) max_a' Q(s',a'))| ≤ tol`` for every tried
   (s, a) in that part.

With γ = 1 and a strictly negative learning reward on every move (agent=tabular's step cost), every
cycle loses reward, so the backup has exactly one fixed point: the optimal Q of the known MDP,
which by (1) is the true MDP's optimal Q on every cell the start can reach. Its greedy path from
the start is then optimal for the learning reward. Both checks cost a few table gathers per evaluation.

Waiting for *every* action of every reachable cell to be tried is slow (a rarely visited corner
holds the stop up for hundreds of thousands of frames), and most untried moves cannot matter. With
γ = 1 and every move's learning reward at most ``r_max < 0`` (the agent's own reward function:
agent=tabular's step cost), an untried move (s, a) is harmless when even its best case cannot beat the
start's value: every path from the start through it first follows tried moves to s (return at most
``g(s)``, the best return over tried moves, computed here) and then needs at least
``1 + |s' − goal|₁`` more moves (Manhattan distance from the cell it leads to on the grid), so it
returns at most ``g(s) + (1 + |s' − goal|₁) r_max + goal reward`` (:func:`optimistic_q`). Only untried
moves above the start's value block the stop. That bound uses the grid's geometry, the goal's
position and the agent's reward function, never a level the rovers have not seen.

The rule assumes deterministic moves (the paper's experiments): a (cell, action) seen with two
different outcomes makes :meth:`TransitionModel.check` refuse, rather than stop on a wrong model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from hopper_rl.agents.learning import learning_rewards
from hopper_rl.env.rules import ACTION_DELTAS, Rewards
from hopper_rl.errors import HopperError


@dataclass(frozen=True)
class FixedPointCheck:
    covered: bool            # no untried move could still beat the start's value, and the greedy path is known
    residual: float          # max Bellman residual over the tried moves that could matter (and the greedy path's)
    reachable_cells: int     # cells reachable from the start(s) through tried non-terminal moves
    untried: int             # (cell, action) pairs among them never tried ...
    open: int                # ... of which the optimistic bound says they might beat the start's value

    def holds(self, tol: float) -> bool:
        return self.covered and self.residual <= tol


class TransitionModel:
    """The deterministic MDP as the agent has seen it: per flat (cell, action) its outcome."""

    def __init__(self, cells: int, actions: int = 4) -> None:
        self.cells, self.actions = cells, actions
        self.tried = torch.zeros(cells, actions, dtype=torch.bool)
        self.next_state = torch.zeros(cells, actions, dtype=torch.int64)
        self.reward = torch.zeros(cells, actions, dtype=torch.float64)
        self.terminated = torch.zeros(cells, actions, dtype=torch.bool)
        self.contradictions = 0  # observations that disagreed with an earlier one (stochastic moves)

    @classmethod
    def of_moves(cls, next_state: torch.Tensor, reward: torch.Tensor, terminated: torch.Tensor) -> TransitionModel:
        """A model over deterministic moves whose outcomes (``[cells, actions]`` tables) are known
        up front, nothing tried yet: the engine then only marks :attr:`tried` (a move's outcome is
        its table entry, so recording it again could never disagree)."""
        model = cls(*next_state.shape)
        model.next_state.copy_(next_state)
        model.reward.copy_(reward)
        model.terminated.copy_(terminated)
        return model

    def observe(self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor,
                reward: torch.Tensor, terminated: torch.Tensor) -> None:
        """Record a batch of transitions (flat tensors of equal length)."""
        state, action = state.reshape(-1).long(), action.reshape(-1).long()
        next_state, terminated = next_state.reshape(-1).long(), terminated.reshape(-1).bool()
        reward = reward.reshape(-1).double()
        seen = self.tried[state, action]
        differs = seen & ((self.next_state[state, action] != next_state)
                          | (self.terminated[state, action] != terminated)
                          | ((self.reward[state, action] - reward).abs() > 1e-9))
        self.contradictions += int(differs.sum())
        self.tried[state, action] = True
        self.next_state[state, action] = next_state
        self.reward[state, action] = reward
        self.terminated[state, action] = terminated

    def reachable(self, starts: torch.Tensor) -> torch.Tensor:
        """Cells reachable from ``starts`` (flat cell indices) through tried non-terminal moves."""
        mask = torch.zeros(self.cells, dtype=torch.bool)
        mask[starts.reshape(-1).long()] = True
        live = self.tried & ~self.terminated
        while True:  # breadth-first, one frontier expansion per iteration (≤ cells iterations)
            targets = self.next_state[mask.unsqueeze(-1) & live]
            grown = mask.clone()
            grown[targets] = True
            if bool((grown == mask).all()):
                return mask
            mask = grown

    def best_returns(self, start: int) -> torch.Tensor:
        """g(s): the best return from ``start`` to each cell over tried non-terminal moves (-inf where
        none reaches it). Bellman-Ford by whole-table relaxations; needs every tried move's reward < 0
        (no gainful cycle), which :func:`optimistic_q`'s use guarantees."""
        g = torch.full((self.cells,), -torch.inf, dtype=torch.float64)
        g[start] = 0.0
        live = self.tried & ~self.terminated
        src = torch.arange(self.cells).unsqueeze(-1).expand_as(live)[live]
        dst, reward = self.next_state[live], self.reward[live]
        for _ in range(self.cells):
            new = g.scatter_reduce(0, dst, g[src] + reward, reduce="amax")
            if bool((new == g).all()):
                break
            g = new
        return g

    def greedy_pairs(self, q: torch.Tensor, start: int) -> tuple[torch.Tensor, bool]:
        """The (cell, action) pairs of the greedy path from ``start`` through the known moves, and
        whether it reaches a terminal move over tried pairs only (not: an untried pair or a loop)."""
        on_path = torch.zeros_like(self.tried)
        policy = q.argmax(-1).tolist()
        s, seen = start, set()
        while s not in seen:
            seen.add(s)
            a = policy[s]
            on_path[s, a] = True
            if not bool(self.tried[s, a]):
                return on_path, False
            if bool(self.terminated[s, a]):
                return on_path, True
            s = int(self.next_state[s, a])
        return on_path, False

    def check(self, q_table: torch.Tensor, gamma: float, start: int,
              upper: torch.Tensor | None = None) -> FixedPointCheck:
        """Coverage and Bellman residual of ``q_table`` ([cells, actions]) over the part of the MDP
        reachable from ``start`` (a flat cell index) that could still matter.

        ``upper`` (:func:`optimistic_q`; None: no bound, every move counts) bounds Q* from above. A
        move (s, a) can lie on a path that beats the start's value ``V = max_a Q(start, a)`` only if
        ``g(s) + upper(s, a) ≥ V`` (g: :meth:`best_returns`): untried such moves are *open* and block
        the stop; tried ones, and the greedy path's own moves, must satisfy the Bellman equation. Then
        no path beats V (along a better path every move would be such a move, and the equations
        chain up to ``Q(start, ·) ≥`` its return), and the greedy path earns exactly V."""
        if self.contradictions:
            raise HopperError(f"eval.stop_rule=fixed_point needs deterministic moves, but {self.contradictions} "
                              "observed transitions disagreed with earlier ones")
        q = q_table.detach().double()
        v = q.max(-1).values
        cells = self.reachable(torch.tensor([start])).unsqueeze(-1)
        untried, tried = cells & ~self.tried, cells & self.tried
        if upper is None:
            hope = torch.ones_like(self.tried)
        else:
            hope = self.best_returns(start).unsqueeze(-1) + upper.double() >= v[start] - 1e-9
        on_path, path_known = self.greedy_pairs(q, start)
        open_pairs = (untried & hope) | (on_path & ~self.tried)
        relevant = (tried & hope) | (on_path & self.tried)
        target = self.backup(q, gamma)
        residual = float((q - target).abs()[relevant].max()) if bool(relevant.any()) else float("inf")
        n_open = int(open_pairs.sum())
        return FixedPointCheck(covered=n_open == 0 and path_known, residual=residual,
                               reachable_cells=int(cells.sum()), untried=int(untried.sum()), open=n_open)

    def backup(self, q: torch.Tensor, gamma: float) -> torch.Tensor:
        """The Bellman optimality backup of ``q`` ([cells, actions]) through the known outcomes,
        ``r + γ (1 − terminated) max_a' q(s', a')`` for every (cell, action), in ``q``'s dtype."""
        live = (~self.terminated).to(q.dtype) * gamma
        return self.reward.to(q.dtype) + live * q.max(-1).values[self.next_state]

    @torch.no_grad()
    def sweep(self, q: torch.Tensor, gamma: float, max_sweeps: int) -> int:
        """Bellman optimality backups of the Q table ``q`` ([cells, actions], in place) over the
        tried moves, ``Q(s,a) <- r + γ (1 − terminated) max_a' Q(s',a')``, until a sweep changes
        nothing or after ``max_sweeps``; untried moves keep their values. Returns the sweeps that
        changed something. (agent.value_sweeps: value iteration over what the rovers have tried,
        so that values reach the start as soon as a route has been walked, not only after TD
        updates have carried them back one sampled move at a time.)"""
        for done in range(max_sweeps):
            new = torch.where(self.tried, self.backup(q, gamma), q)
            if torch.equal(new, q):
                return done
            q.copy_(new)
        return max_sweeps

    def state_dict(self) -> dict[str, Any]:
        return {"tried": self.tried.clone(), "next_state": self.next_state.clone(), "reward": self.reward.clone(),
                "terminated": self.terminated.clone(), "contradictions": self.contradictions}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for key in ("tried", "next_state", "reward", "terminated"):
            getattr(self, key).copy_(state[key])
        self.contradictions = int(state["contradictions"])


def untried_bound(rewards: Rewards, agent: Any, terrain: Any, gamma: float) -> torch.Tensor | None:
    """Upper bounds on Q* of moves not yet tried (:func:`optimistic_q`), from the reward the agent
    learns from (``agent.learning_reward``, else the environment's ``rewards``); None where no such
    bound holds (γ < 1, or a move that costs nothing): then the fixed-point rule waits until every
    reachable move has been tried."""
    rewards = learning_rewards(rewards, agent) or rewards
    step = max(rewards.walk, rewards.roll, rewards.hop)
    if gamma != 1.0 or not step < 0:
        return None
    if terrain.cost_scale is not None:  # gravity-scaled costs: the cheapest move is on the weakest gravity
        step *= float(np.min(terrain.cost_scale))
    return optimistic_q(terrain.height, terrain.width, terrain.goal, step, rewards.goal)


def optimistic_q(height: int, width: int, goal: tuple[int, int], step_reward: float,
                 goal_reward: float) -> torch.Tensor:
    """Upper bounds on Q*(s, a) ([cells, 4], γ = 1) from geometry alone: the move to the grid
    neighbour s' (s itself off the map) and at least ``|s' − goal|₁`` more, each earning at most
    ``step_reward`` (< 0), plus the goal reward. Actions are ``hopper_rl.env.rules.ACTION_DELTAS``."""
    if not step_reward < 0:
        raise HopperError(f"optimistic_q needs a negative per-move reward bound, got {step_reward}")
    ys, xs = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    xs, ys = xs.reshape(-1, 1), ys.reshape(-1, 1)
    deltas = torch.tensor(ACTION_DELTAS)
    nx, ny = xs + deltas[:, 0], ys + deltas[:, 1]
    inside = (nx >= 0) & (nx < width) & (ny >= 0) & (ny < height)
    nx, ny = torch.where(inside, nx, xs), torch.where(inside, ny, ys)
    steps = 1 + (nx - goal[0]).abs() + (ny - goal[1]).abs()
    return steps.double() * step_reward + goal_reward
