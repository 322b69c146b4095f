"""Exact solutions, the ground truth every learning result is scored against."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hopper_rl.env.rules import MoveKind, Rewards
from hopper_rl.oracle.discounted import DiscountedSolution, value_iteration
from hopper_rl.oracle.graph import Model, build_model, move_between
from hopper_rl.oracle.min_energy import MinEnergyPath, min_energy_path, reachable_states
from hopper_rl.terrain import Terrain

__all__ = ["DiscountedSolution", "MinEnergyPath", "Model", "Plan", "build_model",
           "min_energy_path", "path_energy", "reachable_states", "solve", "value_iteration"]


@dataclass(frozen=True)
class Plan:
    reachable: bool
    min_energy: MinEnergyPath | None
    discounted: DiscountedSolution

    def to_json(self) -> dict[str, Any]:
        me = self.min_energy
        return {
            "reachable": self.reachable,
            "min_energy": None if me is None else {
                "energy": me.energy, "steps": me.steps, "moves": me.moves,
                "path": [list(c) for c in me.path],
            },
            "discounted": {
                "value": self.discounted.value,
                "reaches_goal": self.discounted.reaches_goal,
                "path": None if self.discounted.path is None
                else [list(c) for c in self.discounted.path],
            },
        }


def solve(terrain: Terrain, rewards: Rewards = Rewards(), gamma: float = 0.9,
          off_map: str = "blocked") -> Plan:
    model = build_model(terrain, rewards, off_map)
    me = min_energy_path(model)
    return Plan(me is not None, me, value_iteration(model, gamma))


def path_energy(model: Model, path: list[tuple[int, int]]) -> float | None:
    """Energy of a cell path (minus its move rewards); ``None`` if a step is not a feasible move."""
    t = model.terrain
    energy = 0.0
    for a_cell, b_cell in zip(path, path[1:], strict=False):
        s, n = t.index(a_cell), t.index(b_cell)
        a = move_between(model, s, n)
        if a is None:
            return None
        own = model.rewards.of(MoveKind(model.kind[s, a]))
        energy -= own if model.cost_scale is None else own * model.cost_scale[s, a]
    return round(energy, 9)
