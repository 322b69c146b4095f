"""Everything a run needs checked before it starts, without torch: settings, terrain, oracle.

Kept torch-free on purpose: ``python -m hopper_rl.run`` calls :func:`prepare` before importing
torch and TorchRL (4-5 s of imports on a small machine), so a bad map or a typo in a setting is
reported in well under a second, and nothing has been written to the run directory yet.
"""

from __future__ import annotations

from dataclasses import dataclass

from omegaconf import DictConfig

from hopper_rl.env import make_rewards
from hopper_rl.env.rules import Rewards
from hopper_rl.errors import HopperError
from hopper_rl.oracle import Plan, solve

# The settings' checks live next to their typed schemas (hopper_rl/schema.py); re-exported here,
# where a run calls them, with the names the factories accept.
from hopper_rl.schema import (  # noqa: F401
    ACTIVATION_NAMES,
    DUELING_FORMS,
    EPS_ANNEAL_PER,
    LOSS_REDUCTIONS,
    NEW_PRIORITIES,
    OPTIMIZER_NAMES,
    REPLAY_KINDS,
    SAMPLINGS,
    START_MODES,
    STOP_RULES,
    WEIGHT_INITS,
    validate,
)
from hopper_rl.terrain import Terrain, make_terrain


@dataclass(frozen=True)
class Inputs:
    """A run's checked inputs: the terrain, the environment's rewards and the oracle's answer."""

    terrain: Terrain
    rewards: Rewards
    plan: Plan


def prepare(cfg: DictConfig) -> Inputs:
    """Validate the settings, build the terrain and solve it; raise :class:`HopperError` on bad input."""
    validate(cfg)
    terrain = make_terrain(cfg.terrain)
    rewards = make_rewards(cfg.env.reward)
    plan = solve(terrain, rewards, float(cfg.agent.gamma), str(cfg.env.off_map))
    if not plan.reachable:
        raise HopperError(f"goal {list(terrain.goal)} is unreachable from start {list(terrain.start)}")
    return Inputs(terrain, rewards, plan)
