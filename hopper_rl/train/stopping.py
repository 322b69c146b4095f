"""A sound stopping rule for tabular agents (``eval.stop_rule=fixed_point``, used by agent=fast).

The older rule ("the greedy path and the start's value did not change for k evaluations") can fire
while a better route's values are still travelling back from the goal: on a 40 x 25 terraced map it
stopped two seeds of agent=fast on a path of energy 1.25 while the optimum was 1.10. A path that
stays put says nothing about values that have not arrived yet.

This rule stops only on evidence that no better route exists among everything the agent could
still learn, read off the agent's own experience (never the oracle):

1. **Coverage.** :class:`TransitionModel` records, for each (cell, action) the rovers tried, the
   next cell, the learning reward and whether the move ended the episode. Starting from the cells
   episodes start in, the cells reachable through tried, non-terminal moves must have *every*
   action tried: then the agent knows the whole part of the MDP its start cells can reach.
2. **Fixed point.** The Q table is a fixed point of the Bellman optimality backup over those
   transitions: ``|Q(s,a) − (r + γ (1 − terminated) max_a' Q(s',a'))| ≤ tol`` for every tried
   (s, a) in that part.

With γ = 1 and a strictly negative learning reward on every move (agent=fast's step cost), every
cycle loses reward, so the backup has exactly one fixed point: the optimal Q of the known MDP,
which by (1) is the true MDP's optimal Q on every cell the start can reach. Its greedy path is
then optimal for the learning reward. Both checks cost a few table gathers per evaluation.

The rule assumes deterministic moves (the paper's experiments): a (cell, action) seen with two
different outcomes makes :meth:`TransitionModel.check` refuse, rather than stop on a wrong model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from hopper_rl.errors import HopperError

STOP_RULES = ("stable", "fixed_point")


@dataclass(frozen=True)
class FixedPointCheck:
    covered: bool            # every action of every cell reachable from the starts was tried
    residual: float          # max Bellman residual over those tried (cell, action) pairs
    reachable_cells: int     # cells reachable from the starts through tried non-terminal moves
    untried: int             # (cell, action) pairs among them never tried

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

    def check(self, q_table: torch.Tensor, gamma: float, starts: torch.Tensor) -> FixedPointCheck:
        """Coverage and Bellman residual of ``q_table`` ([cells, actions]) over the known part."""
        if self.contradictions:
            raise HopperError(f"eval.stop_rule=fixed_point needs deterministic moves, but {self.contradictions} "
                              "observed transitions disagreed with earlier ones")
        q = q_table.detach().double()
        cells = self.reachable(starts)
        untried = int((~self.tried[cells]).sum())
        pairs = cells.unsqueeze(-1) & self.tried
        best_next = q.max(-1).values[self.next_state]
        target = self.reward + gamma * (~self.terminated).double() * best_next
        residual = float((q - target).abs()[pairs].max()) if bool(pairs.any()) else float("inf")
        return FixedPointCheck(covered=untried == 0, residual=residual,
                               reachable_cells=int(cells.sum()), untried=untried)

    def state_dict(self) -> dict[str, Any]:
        return {"tried": self.tried.clone(), "next_state": self.next_state.clone(), "reward": self.reward.clone(),
                "terminated": self.terminated.clone(), "contradictions": self.contradictions}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for key in ("tried", "next_state", "reward", "terminated"):
            getattr(self, key).copy_(state[key])
        self.contradictions = int(state["contradictions"])


def start_cells(cells: int, goal: int, start: int, start_mode: str) -> torch.Tensor:
    """Flat indices of the cells an episode can start in (``env.start_mode``)."""
    if start_mode == "random":
        return torch.tensor([c for c in range(cells) if c != goal], dtype=torch.int64)
    return torch.tensor([start], dtype=torch.int64)
