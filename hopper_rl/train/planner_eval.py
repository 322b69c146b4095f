"""Scoring a planner network zero-shot against the exact oracle, map by map.

The network acts from the ``map`` observation only (:func:`planner_q_table`); the oracle only
scores: the rollout is the environment's own greedy rollout (:func:`greedy_rollout`, stepping the
true rules), and the reference is :func:`~hopper_rl.oracle.min_energy_path` on the same map.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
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



# The sweep's end screen (hopper_rl.sweep_progress.SweepSummary) scores a planner on at most this
# many of the sweep's distinct maps: each is one inference and one oracle solve, 3-4 s on a
# 30 x 30 map on this loaded machine, and a sweep over many windows (terrain=body) should not
# wait on them all.
SWEEP_MAPS = 4
# the run overrides that choose the map and the rewards, handed on to the evaluate command
MAP_KEYS = ("terrain", "exp", "env")


def sweep_maps(job_dirs: Iterable[Path], checkpoint: Path) -> list[dict[str, Any]]:
    """A planner checkpoint scored zero-shot on each distinct map (terrain, rewards, off-map rule,
    step cap) of a sweep's jobs, as each job composed it (its ``.hydra/config.yaml``).

    One row per map: ``{"terrain", "jobs", "command", "score"}``, ``score`` as :func:`score`
    measures it (the planner's greedy rollout against the oracle's min-energy path on that map) and
    ``command`` the ``hopper_rl.evaluate`` line that prints the same; or ``{"terrain", "jobs",
    "skipped": reason}``; past :data:`SWEEP_MAPS` maps, one last row ``{"more_maps": n}``. A planner
    file that cannot be loaded is a :class:`HopperError`."""
    import json

    from omegaconf import OmegaConf

    from hopper_rl.agents.planner import load_planner
    from hopper_rl.env import make_rewards
    from hopper_rl.errors import HopperError
    from hopper_rl.terrain import make_terrain

    maps: dict[str, dict[str, Any]] = {}
    for d in map(Path, job_dirs):
        try:
            cfg = OmegaConf.load(d / ".hydra" / "config.yaml")
            overrides = [str(o) for o in OmegaConf.load(d / ".hydra" / "overrides.yaml")]
            key = json.dumps(OmegaConf.to_container(OmegaConf.masked_copy(cfg, ["terrain", "env"]), resolve=True),
                             sort_keys=True)
        except Exception:  # noqa: BLE001 - a job without a readable config has no map to score
            continue
        maps.setdefault(key, {"cfg": cfg, "overrides": overrides, "jobs": []})["jobs"].append(d.name)
    if not maps:
        return []
    planner, _ = load_planner(checkpoint)
    rows: list[dict[str, Any]] = []
    for row in list(maps.values())[:SWEEP_MAPS]:
        cfg = row["cfg"]
        try:
            terrain = make_terrain(cfg.terrain)
        except HopperError as exc:
            rows.append({"terrain": "?", "jobs": row["jobs"], "skipped": str(exc)})
            continue
        if float(cfg.env.get("slip", 0.0)) != 0.0:
            rows.append({"terrain": terrain.name, "jobs": row["jobs"],
                         "skipped": f"env.slip={cfg.env.slip}: the planner plans for moves that never slip"})
            continue
        measured = score(planner, terrain, make_rewards(cfg.env.reward), str(cfg.env.off_map), int(cfg.env.max_steps))
        rows.append({"terrain": terrain.name, "jobs": row["jobs"], "score": measured,
                     "command": evaluate_command(checkpoint, row["overrides"])})
    if len(maps) > SWEEP_MAPS:
        rows.append({"more_maps": len(maps) - SWEEP_MAPS})
    return rows


def evaluate_command(checkpoint: Path, run_overrides: list[str]) -> str:
    """The ``hopper_rl.evaluate`` command that scores ``checkpoint`` on the map of a run composed
    from ``run_overrides`` (those that choose the terrain, an experiment or the env settings)."""
    import shlex
    import sys

    from hopper_rl.evaluate import PRETRAINED
    from hopper_rl.train.report import shown_path

    shown = shown_path(Path(sys.executable))
    named = "pretrained" if Path(checkpoint).resolve() == PRETRAINED.resolve() else str(checkpoint)
    keep = [o for o in run_overrides if o.lstrip("+~").split("=")[0].split(".")[0] in MAP_KEYS]
    return shlex.join([shown, "-m", "hopper_rl.evaluate", f"checkpoint={named}", *keep])
