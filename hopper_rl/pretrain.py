"""``python -m hopper_rl.pretrain``: pre-train a planner network that plans on maps it never saw.

    python -m hopper_rl.pretrain                                   # the VIN planner (conf/pretrain.yaml)
    python -m hopper_rl.pretrain planner.arch=conv train.steps=600 # the alternative architecture
    python -m hopper_rl.pretrain hydra.run.dir=/tmp/pt train.steps=50 test_sets.mixed.count=20

**Supervised from the oracle.** Each training map is drawn from the terrain distribution
(:mod:`hopper_rl.terrain.distribution`, training split), labelled by the exact planner
(:func:`~hopper_rl.oracle.replan.optimal_q`: Q* of every cell and action for the min-energy
objective, γ = 1), and written into a TorchRL replay memory of whole maps; each step samples a batch
of maps. The VIN learns its edge model from the oracle's one-step Bellman backups (of its optimal
values, and of noisy versions of them: :func:`labelled_map`) by maximum likelihood
(:meth:`~hopper_rl.agents.planner.VINPlanner.backup_nll`); the conv alternative regresses its Q
maps on Q* where it is defined. The network never sees the
oracle at test time: it plans from the ``map`` observation alone, and the oracle only scores it.

Writes into the run directory: ``checkpoint.pt`` (a planner checkpoint, :func:`load_planner`),
``history.csv`` (the test curve: success and energy gap on held-out maps against training maps
seen) and ``summary.json`` (the test tables). Exit 2 with one ``error:`` line on bad settings.
"""

from __future__ import annotations

import csv
import json
import os
import time
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from hopper_rl.errors import HopperError, exit_on_error


def test_sets(dist: Any, cfg: DictConfig, accept: Any) -> dict[str, list]:
    """The held-out test maps: one block of test-split indices per set (``100000 * k + i``)."""
    out = {}
    for k, (name, spec) in enumerate(cfg.test_sets.items()):
        out[name] = dist.split("test", int(spec["count"]), accept, start=100_000 * k,
                               height=spec.get("height"), width=spec.get("width"))
    return out


def make_distribution(cfg: DictConfig) -> Any:
    from hopper_rl.terrain.distribution import Distribution

    try:
        return Distribution(**OmegaConf.to_container(cfg.terrains, resolve=True))
    except TypeError as exc:
        raise HopperError(f"terrains: {exc}") from None


def _jitter(rng: np.random.Generator, base: Any) -> Any:
    from hopper_rl.env.rules import Rewards

    # Wide cost ranges: the planner takes the rewards as an input, and big differences between the
    # kinds' rewards are what teach the edge model to tell a roll from a walk.
    walk = float(-rng.uniform(0, 0.3)) if rng.uniform() < 0.3 else 0.0
    return Rewards(walk=walk, roll=float(-rng.uniform(0.02, 1.0)), hop=float(-rng.uniform(0.02, 1.5)),
                   goal=base.goal, hazard=base.hazard)


def labelled_map(terrain: Any, rewards: Any, off_map: str, side: int, noise: float = 0.0,
                 rng: np.random.Generator | None = None) -> dict[str, Any]:
    """One training sample, padded into a ``(side + 2) x (side + 2)`` grid whose extra cells are off
    the map: the observation, the values ``V`` the backup lands on, and the oracle's backup of them.

    ``noise = 0``: ``V`` is the oracle's optimal value (goal reward minus min energy to go) and the
    targets are Q* (:func:`~hopper_rl.oracle.replan.optimal_q`), defined where the goal is reachable.
    ``noise > 0``: ``V`` is that plus Gaussian noise on every cell, and the targets are the exact
    Bellman backup ``r(s, a) + V(s')`` under the true rules (hazard: its reward; blocked: a walk's
    reward plus ``V(s)``), defined everywhere. Near the optimum most moves change V by little or
    nothing, so Q* alone barely tells a walk from a blocked move; backups of perturbed values do.
    """
    import torch

    from hopper_rl.env.observations import map_observation
    from hopper_rl.env.rules import MoveKind
    from hopper_rl.oracle import build_model
    from hopper_rl.oracle.replan import cost_to_go, optimal_q

    model = build_model(terrain, rewards, off_map)
    ctg = cost_to_go(model)
    q, defined = optimal_q(model, ctg)
    n = terrain.levels.size
    value = np.where(ctg.reachable, rewards.goal - np.where(ctg.reachable, ctg.energy, 0.0), 0.0)
    if noise > 0:
        value = value + (rng or np.random.default_rng()).normal(0.0, noise, size=n)
        goal = terrain.index(terrain.goal)
        land = value.copy()
        land[goal] = rewards.goal
        kind = model.kind
        move_r = np.select([kind == int(MoveKind.ROLL), kind == int(MoveKind.HOP)], [rewards.roll, rewards.hop],
                           rewards.walk)
        q = move_r + land[model.next_state]
        q = np.where(kind == int(MoveKind.BLOCKED), rewards.walk + value[:, None], q)
        q = np.where(kind == int(MoveKind.HAZARD), rewards.hazard, q)
        defined = np.ones_like(defined)
        defined[goal] = False
    h, w = terrain.height, terrain.width
    g = side + 2
    obs = np.zeros((4, g, g), np.float32)
    obs[1] = 1.0
    obs[:, : h + 2, : w + 2] = map_observation(terrain.levels, terrain.start, terrain.goal)
    target = np.zeros((4, g, g))
    mask = np.zeros((4, g, g), bool)
    target[:, 1 : h + 1, 1 : w + 1] = q.T.reshape(4, h, w)
    mask[:, 1 : h + 1, 1 : w + 1] = defined.T.reshape(4, h, w)
    landing = np.zeros((g, g))
    landing[1 : h + 1, 1 : w + 1] = value.reshape(h, w)
    here = landing.copy()
    landing[terrain.goal[1] + 1, terrain.goal[0] + 1] = rewards.goal
    blocked = rewards.hazard if off_map == "hazard" else rewards.walk
    kinds = np.array([rewards.walk, rewards.roll, rewards.hop, rewards.hazard, blocked])
    return {"observation": torch.as_tensor(obs), "target": torch.as_tensor(target, dtype=torch.float32),
            "mask": torch.as_tensor(mask), "landing": torch.as_tensor(landing, dtype=torch.float32),
            "here": torch.as_tensor(here, dtype=torch.float32),
            "rewards": torch.as_tensor(kinds, dtype=torch.float32)}


def evaluate_sets(planner: Any, sets: dict[str, list], rewards: Any, off_map: str) -> dict[str, Any]:
    from hopper_rl.train.planner_eval import score, summarize

    return {name: summarize(score(planner, t, rewards, off_map) for t in maps) for name, maps in sets.items()}


def pretrain(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    import torch
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from hopper_rl.agents.planner import make_planner, planner_state
    from hopper_rl.env import make_rewards
    from hopper_rl.oracle.replan import goal_reachable
    from hopper_rl.terrain.distribution import fingerprint, paper_fingerprints
    from hopper_rl.train.checkpoint import atomic_save
    from hopper_rl.train.planner_eval import score, summarize

    torch.manual_seed(int(cfg.seed))
    tcfg = cfg.train
    if int(tcfg.steps) < 1 or int(tcfg.batch_size) < 1 or int(tcfg.memory) < int(tcfg.batch_size):
        raise HopperError("train: need steps >= 1, batch_size >= 1 and memory >= batch_size")
    rewards = make_rewards(cfg.env.reward)
    off_map = str(cfg.env.off_map)
    dist = make_distribution(cfg)

    def accept(t: Any) -> bool:
        return goal_reachable(t, rewards, off_map)

    planner = make_planner(cfg.planner)  # bad settings fail here, before minutes of test-map building
    if not cfg.test_sets:
        raise HopperError("test_sets: at least one held-out test set is needed (the test curve uses the first)")
    t0 = time.perf_counter()
    sets = test_sets(dist, cfg, accept)
    curve_maps = sets[next(iter(sets))][: int(tcfg.eval_maps)]
    excluded = paper_fingerprints() | {fingerprint(t.levels) for maps in sets.values() for t in maps}
    planner.set_rewards(rewards, off_map)
    opt = torch.optim.Adam(planner.parameters(), lr=float(tcfg.lr))
    memory = TensorDictReplayBuffer(storage=LazyTensorStorage(int(tcfg.memory)), batch_size=int(tcfg.batch_size))
    jitter_rng = np.random.default_rng(int(cfg.seed))
    vin = planner.arch == "vin"
    side = int(dist.max_side)
    history: list[dict[str, Any]] = []
    noise_levels = [float(v) for v in tcfg.value_noise]
    drawn = 0

    def add_maps(count: int) -> None:
        nonlocal drawn
        samples = []
        for _ in range(count):
            t = dist.draw("train", drawn, accept, exclude=excluded)
            drawn += 1
            r = _jitter(jitter_rng, rewards) if (vin and tcfg.reward_jitter) else rewards
            noise = float(jitter_rng.choice(noise_levels)) if vin else 0.0
            samples.append(labelled_map(t, r, off_map, side, noise, jitter_rng))
        memory.extend(TensorDict({k: torch.stack([s[k] for s in samples]) for k in samples[0]},
                                 batch_size=[count]))

    def curve_point(step: int, loss: float) -> None:
        planner.eval()
        s = summarize(score(planner, t, rewards, off_map) for t in curve_maps)
        planner.train()
        history.append({"step": step, "maps_seen": drawn, "seconds": round(time.perf_counter() - t0, 2),
                        "loss": loss, "reached": s["reached"], "exact": s["exact"],
                        "mean_excess": s["mean_excess"]})

    add_maps(int(tcfg.batch_size))
    loss_value = float("nan")
    curve_point(0, loss_value)
    steps_done = 0
    for step in range(1, int(tcfg.steps) + 1):
        add_maps(int(tcfg.new_maps_per_step))
        batch = memory.sample()
        mask = batch["mask"]
        # Each map's errors in units of its largest move cost: a walk and a roll must be as
        # distinguishable on a map with cheap moves as on one with dear ones.
        scale = batch["rewards"][:, :3].abs().amax(dim=1).clamp(min=0.05)
        if vin:
            loss = planner.backup_nll(batch["observation"], batch["landing"], batch["here"], batch["rewards"],
                                      batch["target"], mask, scale)
        else:
            q = planner.q_maps(batch["observation"])
            loss = (((q - batch["target"]) / scale[:, None, None, None])[mask] ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        loss_value = float(loss.detach())
        steps_done = step
        if step % int(tcfg.eval_every) == 0 or step == int(tcfg.steps):
            curve_point(step, loss_value)
        if time.perf_counter() - t0 > float(tcfg.max_seconds):
            if history[-1]["step"] != step:
                curve_point(step, loss_value)
            break
    train_seconds = time.perf_counter() - t0
    planner.eval()
    tables = evaluate_sets(planner, sets, rewards, off_map)
    summary = {"arch": planner.arch, "steps": steps_done, "maps_seen": drawn,
               "train_seconds": round(train_seconds, 1), "test": tables,
               "parameters": sum(p.numel() for p in planner.parameters())}
    state = planner_state(planner, config=OmegaConf.to_container(cfg, resolve=True), summary=summary,
                          history=history)
    atomic_save(state, run_dir / "checkpoint.pt")
    with (run_dir / "history.csv.tmp").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(history[0]))
        writer.writeheader()
        writer.writerows(history)
    os.replace(run_dir / "history.csv.tmp", run_dir / "history.csv")
    (run_dir / "summary.json.tmp").write_text(json.dumps(summary, indent=2) + "\n")
    os.replace(run_dir / "summary.json.tmp", run_dir / "summary.json")
    return summary


@hydra.main(config_path="../conf", config_name="pretrain", version_base="1.3")
@exit_on_error
def main(cfg: DictConfig) -> None:
    import torch

    torch.set_num_threads(int(cfg.threads))
    summary = pretrain(cfg, Path(HydraConfig.get().runtime.output_dir))
    print(json.dumps(summary))


if __name__ == "__main__":
    from hopper_rl.cli import run_entry

    run_entry(main)
