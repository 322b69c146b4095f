"""Greedy rollouts: the path the current Q network would take, scored against the oracle."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from hopper_rl.env.hopper_env import HopperEnv


@dataclass(frozen=True)
class GreedyResult:
    path: list[tuple[int, int]]  # start .. last cell reached
    reached: bool
    energy: float | None  # minus the move rewards, when the goal was reached
    steps: int
    discounted_return: float

    def to_json(self) -> dict:
        d = asdict(self)
        d["path"] = [list(c) for c in self.path]
        return d


@torch.no_grad()
def greedy_q_table(qnet: torch.nn.Module, env: HopperEnv) -> torch.Tensor:
    """Q(s, ·) for every cell at once: one forward pass over the observation table."""
    return qnet(env.observations)


def greedy_rollout(q_table: torch.Tensor, env: HopperEnv, gamma: float,
                   max_steps: int | None = None) -> GreedyResult:
    """Follow argmax-Q (``q_table``: :func:`greedy_q_table`) from the start cell until a terminal
    move, the step cap, or a cell seen before (a deterministic policy that revisits a cell loops
    for ever). Scored with ``env``'s own rewards."""
    policy = q_table.argmax(dim=-1).tolist()
    table, terrain = env.table, env.terrain
    s = terrain.index(terrain.start)
    seen, path = {s}, [terrain.start]
    ret, discount, reached, move_reward_sum = 0.0, 1.0, False, 0.0
    for _ in range(max_steps or env.max_steps):
        a = policy[s]
        r = float(table.reward[s, a])
        reached = bool(table.reached_goal[s, a])
        ret += discount * r
        discount *= gamma
        move_reward_sum += r - (env.rewards.goal if reached else 0.0)
        terminal = bool(table.terminal[s, a])
        s = int(table.next_state[s, a])
        path.append(terrain.cell(s))
        if terminal or s in seen:
            break
        seen.add(s)
    energy = round(-move_reward_sum, 9) + 0.0 if reached else None  # + 0.0: no "-0.0"
    return GreedyResult(path, reached, energy, len(path) - 1, ret)
