"""``python -m hopper_rl.closed_loop``: acting on a map that is wrong.

The rover believes a map (``terrain``, e.g. B) while the true ground differs (the believed map
perturbed by ``truth.percent`` % with ``truth.seed``, §4.2.2's ±1 level per changed cell, or a file
``truth.path``). Standing on a cell it senses the true levels of every cell within ``sense_radius``
(Euclidean, in cells) and writes them into its belief. Three controllers on the same episode:

- ``open_loop`` (a): the oracle's min-energy plan on the believed map, executed move by move on the
  true ground with no sensing (a move that turns out to be a hazard ends the episode);
- ``replan`` (b): follow the oracle's plan on the belief; whenever sensing contradicts the belief,
  replan from where it stands with the exact planner on the updated belief (the D* Lite idea, done
  by re-running the exact planner);
- ``policy`` (c): the pre-trained planner network fed the ``map`` observation of its belief at
  every step (``checkpoint``, default ``pretrained``).

Each is scored on the true ground: success, energy (the true move costs of the path walked) and
the excess over the true optimum (the oracle on the true map, from the start). ``episodes=N`` runs
truth seeds ``truth.seed .. truth.seed + N - 1`` and prints a JSON table; ``recording=PATH.rrd``
records the policy's first episode (believed vs true cells, path and value map per step).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper_rl.env.rules import MoveKind, Rewards, move
from hopper_rl.errors import HopperError
from hopper_rl.terrain import Cell, Terrain

CONTROLLERS = ("open_loop", "replan", "policy")


@dataclass
class Episode:
    controller: str
    reached: bool
    energy: float | None  # true move costs of the path, when it reached the goal
    steps: int
    replans: int
    path: list[Cell]
    believed: list[np.ndarray]  # belief when standing on path[t] (after sensing there)
    end: str  # goal | hazard | no_plan | step_cap

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("believed")
        d["path"] = [list(c) for c in self.path]
        return d


def sense(belief: np.ndarray, true: np.ndarray, cell: Cell, radius: float) -> bool:
    """Copy the true levels within ``radius`` of ``cell`` into ``belief``; whether any differed."""
    h, w = true.shape
    x, y = cell
    yy, xx = np.mgrid[0:h, 0:w]
    seen = (xx - x) ** 2 + (yy - y) ** 2 <= radius**2
    changed = bool(np.any(belief[seen] != true[seen]))
    belief[seen] = true[seen]
    return changed


def oracle_moves(levels: np.ndarray, cell: Cell, goal: Cell, rewards: Rewards, off_map: str) -> list[int] | None:
    """The exact planner's min-energy action sequence from ``cell`` on ``levels``, or None."""
    from hopper_rl.oracle import build_model, min_energy_path
    from hopper_rl.oracle.graph import move_between

    terrain = Terrain(levels, cell, goal)
    model = build_model(terrain, rewards, off_map)
    best = min_energy_path(model)
    if best is None:
        return None
    states = [terrain.index(c) for c in best.path]
    return [int(move_between(model, s, n)) for s, n in zip(states, states[1:], strict=False)]


def run_episode(controller: str, prior: np.ndarray, true: Terrain, radius: float, rewards: Rewards,
                off_map: str = "blocked", policy: Callable[[np.ndarray, Cell, Cell], int] | None = None,
                max_steps: int | None = None) -> Episode:
    """One episode of ``controller`` from ``true.start``; ``policy(belief, cell, goal) -> action``."""
    if controller not in CONTROLLERS:
        raise HopperError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    if controller == "policy" and policy is None:
        raise HopperError("the policy controller needs a policy")
    belief = np.array(prior, dtype=np.int64, copy=True)
    if belief.shape != true.levels.shape:
        raise HopperError(f"believed map is {belief.shape[1]} x {belief.shape[0]}, true map "
                          f"{true.width} x {true.height}")
    cap = max_steps or 4 * true.levels.size
    cell, goal = true.start, true.goal
    if controller != "open_loop":
        sense(belief, true.levels, cell, radius)
    path, believed = [cell], [belief.copy()]
    energy, replans, plan = 0.0, 0, None
    if controller != "policy":
        plan = oracle_moves(belief, cell, goal, rewards, off_map)
        if plan is None:
            return Episode(controller, False, None, 0, 0, path, believed, "no_plan")
    for step in range(cap):
        if controller == "policy":
            action = int(policy(belief, cell, goal))
        else:
            action = plan.pop(0)
        result = move(true.levels, cell, action, goal, rewards, off_map)
        if result.kind == MoveKind.HAZARD:
            return Episode(controller, False, None, step + 1, replans, path + [result.cell], believed, "hazard")
        energy -= rewards.of(result.kind)
        cell = result.cell
        path.append(cell)
        if result.reached_goal:
            believed.append(belief.copy())
            return Episode(controller, True, round(energy, 9) + 0.0, step + 1, replans, path, believed, "goal")
        if controller != "open_loop":
            contradicted = sense(belief, true.levels, cell, radius)
            if controller == "replan" and (contradicted or not plan):
                plan = oracle_moves(belief, cell, goal, rewards, off_map)
                replans += 1
                if plan is None:
                    believed.append(belief.copy())
                    return Episode(controller, False, None, step + 1, replans, path, believed, "no_plan")
        elif not plan:
            break
        believed.append(belief.copy())
    return Episode(controller, False, None, len(path) - 1, replans, path, believed, "step_cap")


def network_policy(planner: Any, rewards: Rewards, off_map: str) -> Callable[[np.ndarray, Cell, Cell], int]:
    """The planner network acting from the ``map`` observation of the belief alone."""
    import torch

    from hopper_rl.env.observations import map_observation

    planner.set_rewards(rewards, off_map)

    def act(belief: np.ndarray, cell: Cell, goal: Cell) -> int:
        obs = torch.as_tensor(map_observation(belief, cell, goal))
        with torch.no_grad():
            return int(planner(obs[None])[0].argmax())

    return act


def compare(prior: np.ndarray, true: Terrain, radius: float, rewards: Rewards, off_map: str,
            policy: Callable[[np.ndarray, Cell, Cell], int]) -> dict[str, Any]:
    """The three controllers on one episode, against the true optimum."""
    from hopper_rl.oracle import build_model, min_energy_path

    best = min_energy_path(build_model(true, rewards, off_map))
    out: dict[str, Any] = {"true_optimum": None if best is None else best.energy}
    for c in CONTROLLERS:
        ep = run_episode(c, prior, true, radius, rewards, off_map, policy)
        row = ep.to_json()
        row["excess"] = None if not ep.reached or best is None else round(ep.energy - best.energy, 9)
        out[c] = row
    return out


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per controller: success rate, mean energy excess over the true optimum (absolute and
    relative), on the episodes it reached, and on the episodes all three reached."""
    both = [r for r in rows if all(r[c]["reached"] for c in CONTROLLERS)]
    out = {}
    for c in CONTROLLERS:
        reached = [r for r in rows if r[c]["reached"]]
        rel = [r[c]["excess"] / r["true_optimum"] for r in reached if r["true_optimum"]]
        out[c] = {
            "success": len(reached) / len(rows) if rows else 0.0,
            "mean_excess": float(np.mean([r[c]["excess"] for r in reached])) if reached else None,
            "mean_relative_excess": float(np.mean(rel)) if rel else None,
            "mean_excess_common": float(np.mean([r[c]["excess"] for r in both])) if both else None,
            "mean_replans": float(np.mean([r[c]["replans"] for r in rows])) if rows else None,
        }
    out["episodes"] = len(rows)
    out["all_three_reached"] = len(both)
    return out


def _truth(cfg: Any, believed: Terrain, seed: int) -> Terrain:
    from hopper_rl.terrain import load_levels, perturb

    if cfg.truth.get("path"):
        levels = load_levels(str(cfg.truth.path))
        return Terrain(levels, believed.start, believed.goal, name=f"truth:{cfg.truth.path}")
    return perturb(believed, float(cfg.truth.percent), seed)


def main_impl(cfg: Any) -> dict[str, Any]:
    import torch

    from hopper_rl.agents.planner import load_planner
    from hopper_rl.env import make_rewards
    from hopper_rl.evaluate import PRETRAINED
    from hopper_rl.terrain import make_terrain

    torch.set_num_threads(int(cfg.threads))
    believed = make_terrain(cfg.terrain)
    rewards, off_map = make_rewards(cfg.env.reward), str(cfg.env.off_map)
    radius = float(cfg.sense_radius)
    if radius < 1:
        raise HopperError(f"sense_radius must be >= 1 (the rover must see its neighbours), got {radius}")
    episodes = int(cfg.episodes)
    if episodes < 1:
        raise HopperError(f"episodes must be >= 1, got {episodes}")
    path = PRETRAINED if str(cfg.checkpoint) == "pretrained" else Path(str(cfg.checkpoint))
    planner, _ = load_planner(path)
    policy = network_policy(planner, rewards, off_map)
    rows = []
    for i in range(episodes):
        true = _truth(cfg, believed, int(cfg.truth.seed) + i)
        rows.append(compare(believed.levels, true, radius, rewards, off_map, policy))
        if i == 0 and cfg.get("recording"):
            from hopper_rl.oracle import build_model, min_energy_path
            from hopper_rl.record.planner_recording import record_rollout

            ep = run_episode("policy", believed.levels, true, radius, rewards, off_map, policy)
            best = min_energy_path(build_model(true, rewards, off_map))
            record_rollout(Path(str(cfg.recording)), planner, true, ep.path, rewards, off_map,
                           oracle_path=None if best is None else best.path, believed=ep.believed)
    return {"believed": believed.name, "truth": dict(cfg.truth), "sense_radius": radius,
            "summary": summarize(rows),
            "episodes": [{k: (v if k == "true_optimum" else {kk: vv for kk, vv in v.items() if kk != "path"})
                          for k, v in r.items()} for r in rows]}


def _main() -> None:
    import hydra
    from omegaconf import DictConfig

    from hopper_rl.errors import exit_on_error

    @hydra.main(config_path="../conf", config_name="closed_loop", version_base="1.3")
    @exit_on_error
    def main(cfg: DictConfig) -> None:
        print(json.dumps(main_impl(cfg)))

    main()


if __name__ == "__main__":
    from hopper_rl.cli import run_entry

    run_entry(_main)
