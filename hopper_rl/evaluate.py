"""``python -m hopper_rl.evaluate checkpoint=PATH``: roll out a trained policy's greedy path.

The network and the environment settings (observation, rewards, off-map rule, step cap) come
from the checkpoint. The terrain is the checkpoint's own unless the command line overrides any
``terrain`` key or names an experiment, e.g. ``terrain=B terrain.perturb.percent=3`` or
``+exp=perturb3pct`` (its terrain only) to test a pre-trained policy on a perturbed map. Prints
JSON: ``{"terrain", "greedy": {...}, "optimal", "oracle": {...}, "gaps": {"energy", "discounted"}}``
(:func:`hopper_rl.train.evaluation.gaps`). With stochastic transitions (the checkpoint's
``env.slip``, or ``slip=p`` here) it adds ``"stochastic"``: the greedy policy's exact success
probability, expected energy, steps and return under slip, a Monte-Carlo estimate of them
(``slip_episodes`` rollouts) and the slip-aware optimum's
(:func:`hopper_rl.oracle.stochastic.score_policy`).

A planner checkpoint (``python -m hopper_rl.pretrain``; ``checkpoint=pretrained`` is the committed
``checkpoints/pretrained.pt``) plans on the composed terrain, of any size (``terrain=file`` too),
with the rewards, off-map rule and step cap given here (``env.reward.*``, ``env.off_map``,
``env.max_steps``): it has no map or rewards of its own. ``recording=PATH.rrd`` also writes a Rerun
recording of its rollout (map, path step by step, the value map per step).
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from hopper_rl.agents import make_qnet
from hopper_rl.agents.networks import count_height_levels
from hopper_rl.env import make_env, make_rewards
from hopper_rl.errors import HopperError, exit_on_error
from hopper_rl.oracle import solve
from hopper_rl.terrain import make_terrain
from hopper_rl.train.checkpoint import load_checkpoint, terrain_from_state
from hopper_rl.train.evaluation import gaps, greedy_q_table, greedy_rollout

PRETRAINED = Path(__file__).resolve().parent.parent / "checkpoints" / "pretrained.pt"


def _network(ckpt: dict, terrain_size: int, obs_dim: int) -> tuple[DictConfig, torch.nn.Module]:
    """The checkpoint's config and Q network; any mismatch between them is a one-line error."""
    try:
        trained = OmegaConf.create(ckpt["config"])
        # agent.layers_per_levels sized the network by the *training* map's height levels
        levels = count_height_levels(terrain_from_state(ckpt["terrain"]).levels)
        qnet = make_qnet(trained.agent, ckpt["obs_dim"], terrain_size, height_levels=levels)
    except HopperError:
        raise
    except (OmegaConfBaseException, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise HopperError(f"checkpoint's config is damaged ({type(exc).__name__}: {exc})".split("\n")[0]) from None
    try:
        qnet.load_state_dict(ckpt["qnet"])
    except (RuntimeError, KeyError, TypeError, AttributeError) as exc:
        first = str(exc).split("\n")[0]
        raise HopperError(f"checkpoint's network does not match its agent config or this terrain: {first}") from None
    if not all(torch.isfinite(p).all() for p in qnet.state_dict().values()):
        raise HopperError("checkpoint's network holds NaN or infinite weights")
    return trained, qnet


def evaluate_planner(cfg: DictConfig, path: Path) -> dict:
    """A planner checkpoint on the composed terrain, with the command line's rewards."""
    from hopper_rl.agents.planner import load_planner
    from hopper_rl.env.hopper_env import HopperEnv
    from hopper_rl.train.planner_eval import planner_q_table

    planner, _ = load_planner(path)
    terrain = make_terrain(cfg.terrain)
    rewards, off_map = make_rewards(cfg.env.reward), str(cfg.env.off_map)
    env = HopperEnv(terrain, num_envs=1, rewards=rewards, off_map=off_map, observation="index",
                    max_steps=int(cfg.env.max_steps))
    greedy = greedy_rollout(planner_q_table(planner, terrain, rewards, off_map), env, 1.0)
    from hopper_rl.oracle import build_model, min_energy_path

    best = min_energy_path(build_model(terrain, rewards, off_map))  # the objective it plans for (γ = 1)
    oracle = None if best is None else {
        "min_energy": best.energy, "min_energy_steps": best.steps, "path": [list(c) for c in best.path]}
    optimal = bool(oracle and greedy.reached and abs(greedy.energy - oracle["min_energy"]) < 1e-9)
    if cfg.get("recording"):
        from hopper_rl.record.planner_recording import record_rollout

        record_rollout(Path(str(cfg.recording)), planner, terrain, greedy.path, rewards, off_map,
                       oracle_path=None if best is None else best.path)
    return {"terrain": terrain.name, "size": [terrain.width, terrain.height], "checkpoint": str(path),
            "greedy": greedy.to_json(), "optimal": optimal, "oracle": oracle}


def evaluate(cfg: DictConfig, terrain_overridden: bool) -> dict:
    if not cfg.checkpoint:
        raise HopperError("give the checkpoint to evaluate: checkpoint=RUN_DIR/checkpoint.pt")
    path = PRETRAINED if str(cfg.checkpoint) == "pretrained" else Path(str(cfg.checkpoint))
    from hopper_rl.agents.planner import is_planner_file

    if is_planner_file(path):
        return evaluate_planner(cfg, path)
    if str(cfg.checkpoint) == "pretrained":
        raise HopperError(f"the committed planner {path} is missing or not a planner checkpoint")
    ckpt = load_checkpoint(cfg.checkpoint)
    terrain = make_terrain(cfg.terrain) if terrain_overridden else terrain_from_state(ckpt["terrain"])
    try:
        trained_env = OmegaConf.create(ckpt["config"]).env
        env = make_env(trained_env, terrain, num_envs=1)
    except HopperError:
        raise
    except (OmegaConfBaseException, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise HopperError(f"checkpoint's config is damaged ({type(exc).__name__}: {exc})".split("\n")[0]) from None
    if env.observations.shape[1] != ckpt["obs_dim"]:
        raise HopperError(
            f"checkpoint expects {ckpt['obs_dim']} observation features ({trained_env.observation}), "
            f"this terrain gives {env.observations.shape[1]}"
        )
    trained, qnet = _network(ckpt, terrain.levels.size, env.observations.shape[1])
    gamma = float(trained.agent.gamma)
    q_table = greedy_q_table(qnet, env)
    greedy = greedy_rollout(q_table, env, gamma)
    plan = solve(terrain, make_rewards(trained.env.reward), gamma, str(trained.env.off_map))
    oracle = None if not plan.reachable else {
        "min_energy": plan.min_energy.energy, "min_energy_steps": plan.min_energy.steps,
        "discounted_optimum": plan.discounted.value}
    optimal = bool(oracle and greedy.reached and abs(greedy.energy - oracle["min_energy"]) < 1e-9)
    out = {"terrain": terrain.name, "greedy": greedy.to_json(), "optimal": optimal, "oracle": oracle,
           "gaps": None if oracle is None else gaps(greedy, oracle["min_energy"], oracle["discounted_optimum"])}
    slip = trained.env.get("slip", 0.0) if cfg.get("slip") is None else cfg.slip
    if float(slip) != 0.0:  # Eq. 3: the greedy policy scored under slip, exactly and by Monte-Carlo
        from hopper_rl.oracle import build_model
        from hopper_rl.oracle.stochastic import greedy_policy, score_policy

        model = build_model(terrain, make_rewards(trained.env.reward), str(trained.env.off_map))
        out["stochastic"] = score_policy(
            model, greedy_policy(q_table.detach().numpy()), float(slip), int(trained.env.max_steps), gamma,
            episodes=int(cfg.slip_episodes), seed=int(cfg.seed))
    return out


def score_run(run_dir: Path) -> dict:
    """What ``python -m hopper_rl.evaluate checkpoint=RUN_DIR/checkpoint.pt`` prints: the run's final
    network rolled out on its own terrain and scored against the oracle."""
    cfg = OmegaConf.create({"checkpoint": str(Path(run_dir) / "checkpoint.pt"), "slip": None, "seed": 0})
    return evaluate(cfg, terrain_overridden=False)


def run_gaps(run_dir: Path, summary: dict) -> dict:
    """Both gaps to the oracle of a run's final greedy path: its summary's, or, for a run written
    before summaries carried them, the same numbers from its checkpoint (:func:`score_run`; the
    summary's greedy path is the checkpoint network's)."""
    return summary["gaps"] if "gaps" in summary else score_run(run_dir)["gaps"]


@hydra.main(config_path="../conf", config_name="evaluate", version_base="1.3")
@exit_on_error
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(int(cfg.threads))
    overrides = HydraConfig.get().overrides.task
    # an experiment (+exp=perturb2pct) sets the terrain too: it must not be left for the checkpoint's
    overridden = any(o.lstrip("+~").startswith(("terrain", "exp")) for o in overrides)
    print(json.dumps(evaluate(cfg, overridden)))


if __name__ == "__main__":
    from hopper_rl.cli import run_entry

    run_entry(main)
