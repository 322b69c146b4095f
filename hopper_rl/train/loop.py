"""The training loop: terrain -> environment -> collector -> replay -> loss -> logger, top to bottom.

Everything is a TorchRL part instantiated from the config: the batched ``HopperEnv``, a
``Collector`` running an ε-greedy ``QValueActor``, a (prioritized) ``TensorDictReplayBuffer``,
``DQNLoss`` with ``HardUpdate``. One collected batch is ``env.num_envs * collector.steps_per_batch``
frames, followed by ``agent.updates_per_batch`` learning steps; the paper's agent is one rover,
one frame, one update.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.modules import EGreedyModule
from tqdm import tqdm

from hopper_rl.agents import (
    TargetValues,
    anneal_beta,
    is_prioritized,
    make_actor,
    make_loss,
    make_optimizer,
    make_qnet,
    make_replay,
)
from hopper_rl.env import make_env, make_rewards
from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.env.rules import Rewards, transition_table
from hopper_rl.errors import HopperError
from hopper_rl.oracle import solve
from hopper_rl.record import make_recorder
from hopper_rl.terrain import make_terrain
from hopper_rl.train.checkpoint import FORMAT, atomic_save, terrain_state
from hopper_rl.train.evaluation import greedy_q_table, greedy_rollout
from hopper_rl.train.metrics import EPISODE_FIELDS, EVAL_FIELDS, Convergence, CsvLog, EpisodeTracker


def validate(cfg: DictConfig) -> None:
    """Settings that would otherwise fail deep inside TorchRL, or silently mean nonsense."""
    a = cfg.agent
    checks = [
        (cfg.collector.total_frames > 0, f"collector.total_frames must be > 0, got {cfg.collector.total_frames}"),
        (cfg.collector.steps_per_batch > 0, "collector.steps_per_batch must be > 0"),
        (0 <= a.eps_init <= 1 and 0 <= a.eps_end <= 1,
         f"agent.eps_init and agent.eps_end must be in [0, 1], got {a.eps_init}, {a.eps_end}"),
        (a.eps_anneal_steps >= 1, "agent.eps_anneal_steps must be >= 1"),
        (a.updates_per_batch >= 0, "agent.updates_per_batch must be >= 0"),
        (a.learning_starts >= 0, "agent.learning_starts must be >= 0"),
        (cfg.eval.every_frames > 0, "eval.every_frames must be > 0"),
        (0 < a.gamma <= 1, f"agent.gamma must be in (0, 1], got {a.gamma}"),
        (a.lr > 0, f"agent.lr must be positive, got {a.lr}"),
        (a.batch_size <= cfg.replay.size,
         f"agent.batch_size ({a.batch_size}) is larger than the replay memory ({cfg.replay.size})"),
    ]
    for ok, message in checks:
        if not ok:
            raise HopperError(message)


LEARNING_REWARD_KEY = ("next", "learning_reward")


def learning_reward_postproc(env: HopperEnv, agent: DictConfig) -> tuple[Callable | None, str]:
    """The reward the agent learns from, as a collector ``postproc``, and its key.

    ``agent.learning_reward`` (null for the paper's agents) turns each move's environment reward
    ``r`` into ``move_scale * r - step_cost``, and sets its own goal and hazard rewards. With γ = 1
    and goal 0 the value of a cell is minus its cost to go, the min-energy objective; the step cost
    breaks energy ties towards fewer steps and makes wandering worse than any route. It is a table
    lookup by (cell, action), written beside the environment's reward so metrics keep the latter.
    (TorchRL's ``RewardScaling`` is affine in the whole reward, goal bonus included, so it cannot
    express this.)
    """
    spec = agent.get("learning_reward")
    if not spec:
        return None, "reward"
    scale, cost = float(spec.move_scale), float(spec.step_cost)
    if scale <= 0 or cost < 0:
        raise HopperError(f"agent.learning_reward: move_scale must be > 0 and step_cost >= 0, got {scale}, {cost}")
    r = env.rewards
    learning = Rewards(walk=scale * r.walk - cost, roll=scale * r.roll - cost, hop=scale * r.hop - cost,
                       goal=float(spec.goal), hazard=float(spec.hazard))
    t = env.terrain
    table = torch.as_tensor(transition_table(t.levels, t.goal, learning, env.off_map).reward, dtype=torch.float32)
    width = t.width

    def postproc(batch: TensorDictBase) -> TensorDictBase:
        cell = batch.get("cell")
        state = cell[..., 1] * width + cell[..., 0]
        batch.set(LEARNING_REWARD_KEY, table[state, batch.get("action")].unsqueeze(-1))
        return batch

    return postproc, "learning_reward"


def weight_duplicates(sample: TensorDictBase, width: int) -> None:
    """Weight each transition by 1 / (copies of its (cell, action) in the minibatch).

    With a Q table and a summed loss, k copies of one entry would move it k times as far; these
    weights make every entry move by the mean of its targets, so one learning rate is stable on
    any map size. They go in through DQNLoss's own sample-weight key (multiplying any PER
    importance weights)."""
    cell, action = sample.get("cell"), sample.get("action")
    key = (cell[..., 1] * width + cell[..., 0]) * 4 + action
    _, inverse, counts = torch.unique(key, return_inverse=True, return_counts=True)
    weight = 1.0 / counts[inverse].float()
    if "priority_weight" in sample.keys():
        weight = weight * sample.get("priority_weight")
    sample.set("priority_weight", weight)


def value_change(old: torch.Tensor | None, new: torch.Tensor, start: int) -> float:
    """Change of the start cell's value (max_a Q) between two evaluations. With a pessimistic Q
    table it rises whenever a better route's values reach the start, so a path that stays put
    while it is still rising has not settled."""
    return math.inf if old is None else float((new[start] - old[start]).abs())


def write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def train(cfg: DictConfig, run_dir: Path, run_name: str = "run") -> dict:
    """Train one agent; writes episodes.csv, evals.csv, checkpoint.pt, summary.json into run_dir."""
    validate(cfg)
    torch.manual_seed(int(cfg.seed))
    np.random.seed(int(cfg.seed))
    run_dir.mkdir(parents=True, exist_ok=True)

    # -- terrain and the oracle's answer (scoring only; the agent never sees it) --------------
    terrain = make_terrain(cfg.terrain)
    rewards = make_rewards(cfg.env.reward)
    gamma = float(cfg.agent.gamma)
    plan = solve(terrain, rewards, gamma, str(cfg.env.off_map))
    if not plan.reachable:
        raise HopperError(f"goal {list(terrain.goal)} is unreachable from start {list(terrain.start)}")
    oracle = {"min_energy": plan.min_energy.energy, "min_energy_steps": plan.min_energy.steps,
              "min_energy_path": [list(c) for c in plan.min_energy.path],
              "discounted_optimum": plan.discounted.value,
              "discounted_reaches_goal": plan.discounted.reaches_goal}

    # -- environment, policy, loss, replay, collector ------------------------------------------
    env = make_env(cfg.env, terrain, seed=int(cfg.seed))
    obs_dim = env.observations.shape[1]
    postproc, reward_key = learning_reward_postproc(env, cfg.agent)
    qnet = make_qnet(cfg.agent, obs_dim, terrain.levels.size)
    actor = make_actor(qnet, env.action_spec_unbatched)
    explore = EGreedyModule(env.action_spec, eps_init=float(cfg.agent.eps_init),
                            eps_end=float(cfg.agent.eps_end),
                            annealing_num_steps=int(cfg.agent.eps_anneal_steps))
    policy = TensorDictSequential(actor, explore)
    loss_fn, target_updater = make_loss(cfg.agent, actor)
    loss_fn.set_keys(reward=reward_key)
    optim = make_optimizer(cfg.agent, loss_fn)
    target_values = TargetValues(loss_fn, qnet, gamma)
    dedup = bool(cfg.agent.get("dedup_weights", False))
    target_interval = int(cfg.agent.target_update_interval)
    buffer = make_replay(cfg.replay, int(cfg.agent.batch_size), seed=int(cfg.seed))
    prioritized = is_prioritized(buffer)
    total_frames = int(cfg.collector.total_frames)
    frames_per_batch = env.batch_size[0] * int(cfg.collector.steps_per_batch)
    collector = Collector(env, policy, postproc=postproc, frames_per_batch=frames_per_batch, total_frames=total_frames,
                          auto_register_policy_transforms=False)

    # -- logging ----------------------------------------------------------------------------------
    episodes_log = CsvLog(run_dir / "episodes.csv", EPISODE_FIELDS)
    evals_log = CsvLog(run_dir / "evals.csv", EVAL_FIELDS)
    recorder = make_recorder(cfg.record, run_dir, run_name)
    recorder.start(terrain, plan.min_energy.path)
    tracker = EpisodeTracker(env.batch_size[0], terrain.start)
    convergence = Convergence()
    goal = torch.tensor(terrain.goal)
    bar = tqdm(total=total_frames, unit="frame", disable=not cfg.progress, dynamic_ncols=True,
               mininterval=0.5 if sys.stderr.isatty() else 10.0)

    frames, updates, loss_sum, next_eval = 0, 0, 0.0, int(cfg.eval.every_frames)
    first_success: dict | None = None
    recent_success: list[int] = []
    greedy = None
    stopped_early = False
    t0 = time.perf_counter()

    values: torch.Tensor | None = None  # V = max_a Q per cell at the last evaluation

    def evaluate() -> None:
        nonlocal greedy, values
        q_table = greedy_q_table(qnet, env)
        greedy = greedy_rollout(q_table, env, gamma)
        new_values = q_table.max(-1).values
        change = value_change(values, new_values, terrain.index(terrain.start))
        values = new_values
        gap = None if greedy.energy is None else round(greedy.energy - plan.min_energy.energy, 9)
        row = {"episode": tracker.episodes, "frames": frames, "seconds": round(time.perf_counter() - t0, 3),
               "reached": int(greedy.reached), "energy": greedy.energy, "steps": greedy.steps,
               "discounted_return": greedy.discounted_return, "energy_gap": gap,
               "value_change": change, "path": json.dumps([list(c) for c in greedy.path])}
        convergence.add({**row, "path": greedy.path, "reached": greedy.reached})
        evals_log.write([row])
        recorder.log_greedy(tracker.episodes, frames, greedy.path, greedy.reached, greedy.energy)

    for batch in collector:
        # -- store the new frames, and score them for the accumulated Qtarget ----------------
        flat = batch.reshape(-1)
        buffer.extend(flat)
        nxt = batch["next"]
        qtarget = target_values(nxt[reward_key].squeeze(-1), nxt["observation"], nxt["terminated"].squeeze(-1))
        done = nxt["done"].squeeze(-1)
        success = nxt["terminated"].squeeze(-1) & (nxt["cell"] == goal).all(-1)
        frames_at = [frames + env.batch_size[0] * (t + 1) for t in range(batch.shape[1])]
        frames += batch.numel()

        # -- learn ---------------------------------------------------------------------------
        if len(buffer) >= max(int(cfg.agent.learning_starts), int(cfg.agent.batch_size)):
            if prioritized:
                anneal_beta(buffer, cfg.replay, frames, total_frames)
            for _ in range(int(cfg.agent.updates_per_batch)):
                sample = buffer.sample()
                if dedup:
                    weight_duplicates(sample, terrain.width)
                loss = loss_fn(sample)["loss"]
                optim.zero_grad(set_to_none=True)
                loss.backward()
                optim.step()
                if prioritized:
                    # DQNLoss writes the squared TD error; the paper's priority is |TD error| (Eq. 16)
                    sample.set("td_error", sample.get("td_error").sqrt())
                    buffer.update_tensordict_priority(sample)
                target_updater.step()
                explore.step()
                updates += 1
                if updates % target_interval == 0:  # HardUpdate copied on this call
                    target_values.sync()
                loss_sum += float(loss.detach())

        # -- per-episode metrics -----------------------------------------------------------
        elapsed = time.perf_counter() - t0
        rows = tracker.update(nxt["reward"].squeeze(-1), done, success, qtarget,
                              nxt["cell"][0].tolist(), frames_at, elapsed,
                              float(explore.eps), loss_sum, updates)
        for row in rows:
            trajectory = row.pop("_trajectory", None)
            if trajectory is not None:
                recorder.log_trajectory(row["episode"], row["frames"], trajectory)
            recent_success = (recent_success + [row["success"]])[-100:]
            if row["success"] and first_success is None:
                first_success = {"frames": row["frames"], "episode": row["episode"],
                                 "seconds": row["seconds"]}
        if rows:
            episodes_log.write(rows)
            recorder.log_episodes(rows)

        # -- greedy evaluation, stopping rule, checkpoints ----------------------------------
        if frames >= next_eval:
            next_eval = (frames // int(cfg.eval.every_frames) + 1) * int(cfg.eval.every_frames)
            evaluate()
            k = int(cfg.eval.stop_when_stable)
            if k and convergence.settled_for(cfg.eval.get("value_tol")) >= k:
                stopped_early = True
        bar.update(batch.numel())
        bar.set_postfix(fps=f"{frames / max(elapsed, 1e-9):.0f}", ep=tracker.episodes,
                        succ=f"{np.mean(recent_success) if recent_success else 0:.2f}",
                        eps=f"{float(explore.eps):.2f}", refresh=False)
        if stopped_early:
            break
    collector.shutdown()
    bar.close()
    wall = time.perf_counter() - t0
    if not convergence.evals or convergence.evals[-1]["frames"] != frames:
        evaluate()
    episodes_log.close()
    evals_log.close()
    recorder.close()

    atomic_save({
        "format": FORMAT, "config": OmegaConf.to_container(cfg, resolve=True),
        "qnet": qnet.state_dict(), "target": loss_fn.target_value_network_params.state_dict(),
        "optimizer": optim.state_dict(), "epsilon": float(explore.eps), "frames": frames,
        "episodes": tracker.episodes, "obs_dim": obs_dim, "terrain": terrain_state(terrain),
    }, run_dir / "checkpoint.pt")

    summary = {
        "run_name": run_name, "terrain": terrain.name, "agent": str(cfg.agent.name),
        "replay": str(cfg.replay.kind), "seed": int(cfg.seed),
        "frames": frames, "episodes": tracker.episodes, "updates": updates,
        "wall_seconds": round(wall, 3), "frames_per_second": round(frames / max(wall, 1e-9), 1),
        "stopped_early": stopped_early,
        "first_success": first_success,
        "converged_episode": convergence.converged_episode(),
        "greedy": greedy.to_json(),
        # min-energy optimal: the oracle's energy; steps_ratio says how close to its fewest steps
        "optimal": bool(greedy.reached and greedy.energy is not None
                        and math.isclose(greedy.energy, plan.min_energy.energy, abs_tol=1e-9)),
        "steps_ratio": round(greedy.steps / plan.min_energy.steps, 4) if greedy.reached else None,
        "oracle": oracle,
    }
    write_json(run_dir / "summary.json", summary)
    return summary
