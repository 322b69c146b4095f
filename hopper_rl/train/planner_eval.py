"""Scoring a planner network zero-shot against the exact oracle, map by map.

The network acts from the ``map`` observation only (:func:`planner_q_table`); the oracle only
scores: the rollout is the environment's own greedy rollout (:func:`greedy_rollout`, stepping the
true rules), and the reference is :func:`~hopper_rl.oracle.min_energy_path` on the same map.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import torch

from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.env.observations import map_observation
from hopper_rl.env.rules import Rewards
from hopper_rl.oracle import build_model, min_energy_path
from hopper_rl.terrain import Terrain
from hopper_rl.train.evaluation import greedy_rollout

ENERGY_TOL = 1e-9


@torch.no_grad()
def planner_q_table(planner: torch.nn.Module, terrain: Terrain, rewards: Rewards, off_map: str) -> torch.Tensor:
    """``(H * W, 4)`` action values from the map observation at the start cell."""
    planner.set_rewards(rewards, off_map)
    obs = torch.as_tensor(map_observation(terrain.levels, terrain.start, terrain.goal))
    return planner.q_table(obs)


def score(planner: torch.nn.Module, terrain: Terrain, rewards: Rewards = Rewards(),
          off_map: str = "blocked", max_steps: int | None = None) -> dict[str, Any]:
    """One map: the planner's greedy path against the oracle's minimum energy."""
    env = HopperEnv(terrain, num_envs=1, rewards=rewards, off_map=off_map, observation="index",
                    max_steps=max_steps or 4 * terrain.levels.size)
    greedy = greedy_rollout(planner_q_table(planner, terrain, rewards, off_map), env, 1.0)
    best = min_energy_path(build_model(terrain, rewards, off_map))
    opt = None if best is None else best.energy
    exact = bool(greedy.reached and opt is not None and abs(greedy.energy - opt) <= ENERGY_TOL)
    excess = None
    if greedy.reached and opt is not None:
        excess = 0.0 if exact else (greedy.energy - opt) / opt if opt > 0 else float("inf")
    return {"terrain": terrain.name, "size": [terrain.width, terrain.height], "reached": greedy.reached,
            "energy": greedy.energy, "steps": greedy.steps, "optimal_energy": opt,
            "optimal_steps": None if best is None else best.steps, "exact": exact,
            "same_steps": bool(exact and greedy.steps == best.steps), "excess": excess}


def summarize(rows: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """Success rate, exact-optimum rate, mean relative energy excess (reached maps whose optimum is
    above 0; a positive energy where the optimum is 0 counts as 100 %)."""
    rows = list(rows)
    n = len(rows)
    reached = [r for r in rows if r["reached"]]
    excess = [min(1.0, r["excess"]) if np.isinf(r["excess"]) else r["excess"] for r in reached]
    return {
        "maps": n,
        "reached": len(reached) / n if n else 0.0,
        "exact": sum(r["exact"] for r in rows) / n if n else 0.0,
        "exact_and_fewest_steps": sum(r["same_steps"] for r in rows) / n if n else 0.0,
        "mean_excess": float(np.mean(excess)) if excess else None,
    }
