"""Greedy rollouts: the path the current Q network would take, scored against the oracle."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch

from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.oracle import Plan


@dataclass(frozen=True)
class GreedyResult:
    path: list[tuple[int, int]]  # start .. last cell reached
    reached: bool
    energy: float | None  # minus the move rewards, when the goal was reached
    steps: int
    discounted_return: float  # along ``path`` (for a loop: up to the first revisit)
    # the γ-discounted return of one episode flown greedily: for a loop, the cycle repeated to the
    # step cap (a deterministic policy that revisits a cell goes round it until the episode is cut);
    # otherwise the path's. What the discounted gap compares with the oracle's optimum.
    episode_return: float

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
    cap = max_steps or env.max_steps
    s = terrain.index(terrain.start)
    seen, path, rewards = {s}, [terrain.start], []
    ret, discount, reached, move_reward_sum, looped = 0.0, 1.0, False, 0.0, False
    for _ in range(cap):
        a = policy[s]
        r = float(table.reward[s, a])
        rewards.append(r)
        reached = bool(table.reached_goal[s, a])
        ret += discount * r
        discount *= gamma
        move_reward_sum += r - (env.rewards.goal if reached else 0.0)
        terminal = bool(table.terminal[s, a])
        s = int(table.next_state[s, a])
        path.append(terrain.cell(s))
        if terminal or s in seen:
            looped = not terminal
            break
        seen.add(s)
    episode = ret
    if looped:  # the cycle from the revisited cell's first visit, flown on to the step cap
        cycle = rewards[path.index(path[-1]):]
        for t in range(len(rewards), cap):
            episode += discount * cycle[(t - len(rewards)) % len(cycle)]
            discount *= gamma
    energy = round(-move_reward_sum, 9) + 0.0 if reached else None  # + 0.0: no "-0.0"
    return GreedyResult(path, reached, energy, len(path) - 1, ret, episode)


def gaps(greedy: GreedyResult, min_energy: float, discounted_optimum: float) -> dict:
    """The greedy path against the oracle, on both objectives (issue 11 §1):

    - ``energy``: its energy minus the min-energy path's (the mission's objective, the path the
      paper calls optimal); ``None`` when it does not reach the goal;
    - ``discounted``: the oracle's optimal γ-discounted return from the start
      (:mod:`hopper_rl.oracle.discounted`) minus the greedy episode's
      (:attr:`GreedyResult.episode_return`): the objective the agent optimises; 0 when optimal."""
    energy = None if greedy.energy is None else round(greedy.energy - min_energy, 9) + 0.0
    return {"energy": energy, "discounted": round(discounted_optimum - greedy.episode_return, 12) + 0.0}


def oracle_scores(greedy: GreedyResult, plan: Plan) -> dict:
    """A run summary's verdict on its final greedy path, against the oracle's ``plan``: the path,
    whether it is min-energy optimal, its steps over the optimum's, both :func:`gaps`, and the
    oracle's own numbers (one definition for both training engines)."""
    optimal = bool(greedy.reached and greedy.energy is not None
                   and math.isclose(greedy.energy, plan.min_energy.energy, abs_tol=1e-9))
    return {
        "greedy": greedy.to_json(),
        "optimal": optimal,  # min-energy optimal: the oracle's energy
        "steps_ratio": round(greedy.steps / plan.min_energy.steps, 4) if greedy.reached else None,
        "gaps": gaps(greedy, plan.min_energy.energy, plan.discounted.value),  # both objectives
        "oracle": {"min_energy": plan.min_energy.energy, "min_energy_steps": plan.min_energy.steps,
                   "min_energy_path": [list(c) for c in plan.min_energy.path],
                   "discounted_optimum": plan.discounted.value,
                   "discounted_reaches_goal": plan.discounted.reaches_goal},
    }
