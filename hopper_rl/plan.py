"""``python -m hopper_rl.plan``: the exact optimum for a configured terrain and rewards, as JSON.

Same config tree as ``hopper_rl.run``, so every terrain/env/agent override applies::

    python -m hopper_rl.plan terrain=file terrain.path=map.csv terrain.start=[0,0] \
        terrain.goal=[5,5] env.reward.hop=-0.2 agent.gamma=0.95

Prints ``{"reachable", "min_energy": {"energy", "steps", "moves", "path"},
"discounted": {"value", "reaches_goal", "path"}}`` with paths from start to goal inclusive. An
unreachable goal is an error (exit 2), as is any malformed input. With ``terrain=body`` it also
prints ``"map"``: the body, site, window, §2.1's d_n/d_f/sea level, the level histogram and the
hazard share (see ``hopper_rl.terrain.body.Site.summary``). With ``env.slip=p > 0`` (Eq. 3) it
also prints ``"stochastic"``: the exact stochastic oracle's values and outcomes (success
probability, expected energy and steps within ``env.max_steps``) of the slip-aware optimal
policies, of the deterministic optimum's policy and of its path executed blindly
(:func:`hopper_rl.oracle.stochastic.summary`).
"""

from __future__ import annotations

import json

import hydra
from omegaconf import DictConfig

from hopper_rl.env import make_rewards
from hopper_rl.errors import HopperError, exit_on_error
from hopper_rl.oracle import solve
from hopper_rl.terrain import make_terrain


def plan(cfg: DictConfig) -> dict:
    terrain = make_terrain(cfg.terrain)
    result = solve(terrain, make_rewards(cfg.env.reward), float(cfg.agent.gamma), str(cfg.env.off_map))
    if not result.reachable:
        raise HopperError(
            f"goal {list(terrain.goal)} is unreachable from start {list(terrain.start)} "
            "by walking, rolling and hopping"
        )
    out = result.to_json()
    slip = float(cfg.env.get("slip", 0.0) or 0.0)
    if slip != 0.0:
        from hopper_rl.oracle import build_model
        from hopper_rl.oracle.stochastic import summary

        model = build_model(terrain, make_rewards(cfg.env.reward), str(cfg.env.off_map))
        out["stochastic"] = summary(model, float(cfg.agent.gamma), slip, int(cfg.env.max_steps))
    site = getattr(terrain, "site", None)
    if site is not None:  # terrain=body: where the map lies, its levels and hazards
        out["map"] = site.summary(terrain.levels, terrain.cost_scale) | {
            "start": list(terrain.start), "goal": list(terrain.goal)}
    return out


@hydra.main(config_path="../conf", config_name="plan", version_base="1.3")
@exit_on_error
def main(cfg: DictConfig) -> None:
    print(json.dumps(plan(cfg)))


if __name__ == "__main__":
    from hopper_rl.cli import run_entry

    run_entry(main)
