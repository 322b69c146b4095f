"""``python -m hopper_rl.evaluate checkpoint=PATH``: roll out a trained policy's greedy path.

The network and the environment settings (observation, rewards, off-map rule, step cap) come
from the checkpoint. The terrain is the checkpoint's own unless the command line overrides any
``terrain`` key, e.g. ``terrain=B terrain.perturb.percent=3`` to test a pre-trained policy on a
perturbed map. Prints JSON: ``{"terrain", "greedy": {...}, "optimal", "oracle": {...}}``.
"""

from __future__ import annotations

import json

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from hopper_rl.agents import make_qnet
from hopper_rl.env import make_env, make_rewards
from hopper_rl.errors import HopperError, exit_on_error
from hopper_rl.oracle import solve
from hopper_rl.terrain import make_terrain
from hopper_rl.train.checkpoint import load_checkpoint, terrain_from_state
from hopper_rl.train.evaluation import greedy_q_table, greedy_rollout


def evaluate(cfg: DictConfig, terrain_overridden: bool) -> dict:
    if not cfg.checkpoint:
        raise HopperError("give the checkpoint to evaluate: checkpoint=RUN_DIR/checkpoint.pt")
    ckpt = load_checkpoint(cfg.checkpoint)
    trained = OmegaConf.create(ckpt["config"])
    terrain = make_terrain(cfg.terrain) if terrain_overridden else terrain_from_state(ckpt["terrain"])
    env = make_env(trained.env, terrain, num_envs=1)
    if env.observations.shape[1] != ckpt["obs_dim"]:
        raise HopperError(
            f"checkpoint expects {ckpt['obs_dim']} observation features ({trained.env.observation}), "
            f"this terrain gives {env.observations.shape[1]}"
        )
    qnet = make_qnet(trained.agent, ckpt["obs_dim"], terrain.levels.size)
    try:
        qnet.load_state_dict(ckpt["qnet"])
    except (RuntimeError, KeyError) as exc:
        raise HopperError(f"checkpoint's network does not match its agent config: {exc}".split("\n")[0]) from None
    gamma = float(trained.agent.gamma)
    greedy = greedy_rollout(greedy_q_table(qnet, env), env, gamma)
    plan = solve(terrain, make_rewards(trained.env.reward), gamma, str(trained.env.off_map))
    oracle = None if not plan.reachable else {
        "min_energy": plan.min_energy.energy, "min_energy_steps": plan.min_energy.steps,
        "discounted_optimum": plan.discounted.value}
    optimal = bool(oracle and greedy.reached and abs(greedy.energy - oracle["min_energy"]) < 1e-9)
    return {"terrain": terrain.name, "greedy": greedy.to_json(), "optimal": optimal, "oracle": oracle}


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
@exit_on_error
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(int(cfg.threads))
    overrides = HydraConfig.get().overrides.task
    overridden = any(o.lstrip("+~").startswith("terrain") for o in overrides)
    print(json.dumps(evaluate(cfg, overridden)))


if __name__ == "__main__":
    main()
