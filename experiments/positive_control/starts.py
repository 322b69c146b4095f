"""Start cells along terrain B's min-energy route, d steps before the goal (issue 22 §1).

Cells are ``(x, y)`` (column, row), the convention of ``terrain.start`` and of the oracle's paths
(``hopper_rl.terrain.level_map``). A suffix of the oracle's min-energy path (ties broken by fewest
steps) is itself a min-energy path with the fewest steps, so the plan from the returned cell has
exactly ``d`` steps to the goal (checked by ``tests/test_positive_control.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

from hopper_rl.env import make_rewards
from hopper_rl.errors import HopperError
from hopper_rl.oracle import solve
from hopper_rl.terrain import Cell, make_terrain
from hopper_rl.terrain.level_map import Terrain

CONF = Path(__file__).resolve().parents[2] / "conf"
DISTANCES = (5, 10, 20, 30, 55)
GAMMAS = (0.9, 0.95, 0.99)


def compose_exp(overrides: Sequence[str] = ("+exp=terrainB",)) -> DictConfig:
    """The run config tree ``python -m hopper_rl.run OVERRIDES`` would compose."""
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def route(cfg: DictConfig) -> list[Cell]:
    """The oracle's min-energy path start..goal for a composed config."""
    terrain: Terrain = make_terrain(cfg.terrain)
    plan = solve(terrain, make_rewards(cfg.env.reward), float(cfg.agent.gamma), str(cfg.env.off_map))
    if plan.min_energy is None:
        raise HopperError(f"goal {list(terrain.goal)} is unreachable from start {list(terrain.start)}")
    return plan.min_energy.path


def start_cell(d: int, cfg: DictConfig | None = None) -> Cell:
    """The cell ``d`` steps before the goal on the oracle's min-energy path (``d`` = its length: the start)."""
    path = route(cfg if cfg is not None else compose_exp())
    steps = len(path) - 1
    if not 1 <= int(d) <= steps:
        raise HopperError(f"d must be in 1..{steps} (the min-energy route's steps), got {d}")
    return tuple(path[-1 - int(d)])


def gamma_optimum(start: Cell, gamma: float) -> tuple[int, float] | None:
    """Steps and energy of the oracle's γ-discounted optimal path from ``start`` on terrain B (what the
    agent's objective prefers: with γ < 1 the goal reward favours fewer steps over less energy);
    ``None`` when that optimum does not reach the goal."""
    from hopper_rl.oracle import build_model, path_energy

    cfg = compose_exp(["+exp=terrainB", f"terrain.start=[{start[0]},{start[1]}]", f"agent.gamma={gamma}"])
    terrain = make_terrain(cfg.terrain)
    rewards = make_rewards(cfg.env.reward)
    plan = solve(terrain, rewards, float(gamma), str(cfg.env.off_map))
    path = plan.discounted.path
    if path is None:
        return None
    return len(path) - 1, path_energy(build_model(terrain, rewards, str(cfg.env.off_map)), path)
