"""Peer baseline: Stable-Baselines3 DQN with the paper's Table 2 settings on :class:`HopperGymEnv`.

The question it answers is the one a user would ask before picking our TorchRL agents: how long
does an off-the-shelf DQN, configured as the paper says, take until its greedy path is the
minimum-energy path? "Optimal" is scored by the exact oracle (Dijkstra, ``hopper_rl.oracle``),
which never feeds the learner.

    python benchmarks/peers/sb3_dqn.py --terrain discrete|A|B [--perturb 4] --seeds 0 1 --cap 120
    python benchmarks/peers/sb3_dqn.py --terrain discrete --speed 20000    # raw frames/s

One JSON line per seed on stdout (and appended to ``--out`` if given).

Settings (Table 2, §4.2.1): minibatch 32, replay 20000, gamma 0.9, RMSprop lr 0.0025, epsilon
1 -> 0.1 over the first 3600 frames, target copied every 300 steps, 2 hidden layers of 15 ReLU,
observation 'vertices'. The paper does not give learning_starts; 200 is our choice. What SB3 fixes
and the paper does not say: Huber (smooth L1) loss, gradient-norm clipping at 10, torch RMSprop
defaults (alpha 0.99, eps 1e-8), time-outs bootstrapped (``handle_timeout_termination``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[2]
if __package__ in (None, ""):
    # Run as a script: make ``benchmarks.peers`` importable. (torchrl's wheel also ships a
    # top-level ``benchmarks`` namespace package; both portions merge, and only ours has ``peers``.)
    sys.path.insert(0, str(ROOT))

from stable_baselines3 import DQN  # noqa: E402
from stable_baselines3 import __version__ as sb3_version  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.utils import set_random_seed  # noqa: E402

from benchmarks.peers.gym_env import HopperGymEnv  # noqa: E402
from hopper_rl.env.rules import MoveKind, Rewards  # noqa: E402
from hopper_rl.errors import HopperError  # noqa: E402
from hopper_rl.oracle import solve  # noqa: E402
from hopper_rl.terrain import Terrain, make_terrain  # noqa: E402

ENERGY_DECIMALS = 9  # as the oracle: energies are sums of a few decimal costs
STEP_SLACK = 1.05  # a greedy path may take up to 5 % more steps than the oracle's and still count
EPS_ANNEAL_FRAMES = 3600  # §4.2.1: epsilon 1 -> 0.1 over the first 3600 frames
PAPER_DQN: dict[str, Any] = {
    "batch_size": 32,
    "buffer_size": 20_000,
    "learning_rate": 0.0025,
    "exploration_initial_eps": 1.0,
    "exploration_final_eps": 0.1,
    "target_update_interval": 300,
    "learning_starts": 200,
    "train_freq": 1,
    "gradient_steps": 1,
}
NET_ARCH = [15, 15]


@dataclass(frozen=True)
class Greedy:
    """A deterministic greedy rollout from the start cell."""

    outcome: str  # goal | hazard | loop (a cell came back) | cap (max_steps moves)
    steps: int
    energy: float  # minus the move rewards so far (goal/hazard bonuses excluded)
    path: list[tuple[int, int]]


def greedy_rollout(actions: np.ndarray, env: HopperGymEnv) -> Greedy:
    """Follow ``actions[state]`` (the greedy action of every cell) from the start.

    Stops at a terminal move, the step cap, or a repeated cell: under a deterministic greedy
    policy a repeated cell is a loop that never ends (a blocked off-map move repeats at once).
    """
    table, rewards, terrain = env.table, env.rewards, env.terrain
    s = env.start_state
    seen = {s}
    path = [terrain.cell(s)]
    energy = 0.0
    for step in range(1, env.max_steps + 1):
        a = int(actions[s])
        kind = MoveKind(int(table.kind[s, a]))
        if kind != MoveKind.HAZARD:
            energy -= rewards.of(kind)
        n = int(table.next_state[s, a])
        path.append(terrain.cell(n))
        if table.reached_goal[s, a]:
            return Greedy("goal", step, round(energy, ENERGY_DECIMALS), path)
        if table.terminal[s, a]:
            return Greedy("hazard", step, round(energy, ENERGY_DECIMALS), path)
        if n in seen:
            return Greedy("loop", step, round(energy, ENERGY_DECIMALS), path)
        seen.add(n)
        s = n
    return Greedy("cap", env.max_steps, round(energy, ENERGY_DECIMALS), path)


def greedy_of(model: DQN, env: HopperGymEnv) -> Greedy:
    # SB3's own deterministic predict (argmax Q) over every cell at once: one batched forward,
    # then the rollout is table lookups. Touches no RNG, so evaluating does not change training.
    actions, _ = model.policy.predict(env.obs_table, deterministic=True)
    return greedy_rollout(np.asarray(actions), env)


def is_optimal(g: Greedy, oracle_energy: float, oracle_steps: int) -> bool:
    return (
        g.outcome == "goal"
        and round(g.energy, ENERGY_DECIMALS) == round(oracle_energy, ENERGY_DECIMALS)
        and g.steps <= STEP_SLACK * oracle_steps
    )


class _StopAtOptimum(BaseCallback):
    """Greedy evaluation every ``eval_every`` env steps; stops learning at the first optimal one
    or at the wall cap. Also notes the first training episode that reached the goal (the paper's
    Table 3 indicator 1)."""

    def __init__(
        self, env: HopperGymEnv, oracle_energy: float, oracle_steps: int, eval_every: int,
        wall_cap_s: float,
    ) -> None:
        super().__init__(verbose=0)
        self.env_ = env
        self.oracle_energy, self.oracle_steps = oracle_energy, oracle_steps
        self.eval_every, self.wall_cap_s = eval_every, wall_cap_s
        self.t0 = time.perf_counter()  # reset when learning starts
        self.optimal_at: tuple[float, int] | None = None  # (seconds, frames)
        self.first_goal_eval: tuple[float, int] | None = None
        self.first_train_goal: tuple[float, int] | None = None
        self.last: Greedy | None = None
        self.last_eval_frames = -1
        self.evaluations = 0
        self.wall_capped = False

    def _on_training_start(self) -> None:
        # The clock starts here, not at model construction: the first optimiser built in a
        # process imports torch._dynamo (2-4 s here), a one-off cost no later run pays.
        self.t0 = time.perf_counter()

    def evaluate(self) -> Greedy:
        g = greedy_of(self.model, self.env_)
        self.last, self.last_eval_frames = g, self.num_timesteps
        self.evaluations += 1
        return g

    def _on_step(self) -> bool:
        if self.first_train_goal is None and self.locals["infos"][0].get("reached_goal"):
            self.first_train_goal = (time.perf_counter() - self.t0, self.num_timesteps)
        if self.num_timesteps % self.eval_every == 0:
            g = self.evaluate()
            now = time.perf_counter() - self.t0  # after the evaluation: its cost is part of the run
            if g.outcome == "goal" and self.first_goal_eval is None:
                self.first_goal_eval = (now, self.num_timesteps)
            if is_optimal(g, self.oracle_energy, self.oracle_steps):
                self.optimal_at = (now, self.num_timesteps)
                return False
        if time.perf_counter() - self.t0 >= self.wall_cap_s:
            self.wall_capped = True
            return False
        return True


def make_dqn(
    env: HopperGymEnv, seed: int, total_frames: int, gamma: float = 0.9, **overrides: Any
) -> DQN:
    """SB3 DQN with the paper's settings. SB3 anneals epsilon over a *fraction* of the whole run,
    so the fraction is 3600 / total_frames; a run shorter than 3600 frames anneals at the same
    per-frame rate and simply never reaches 0.1 (SB3's schedule is linear beyond fraction 1)."""
    kwargs: dict[str, Any] = dict(PAPER_DQN)
    kwargs["exploration_fraction"] = EPS_ANNEAL_FRAMES / total_frames
    kwargs.update(overrides)
    return DQN(
        "MlpPolicy",
        env,
        gamma=gamma,
        policy_kwargs={
            "net_arch": list(NET_ARCH),
            "activation_fn": torch.nn.ReLU,
            "optimizer_class": torch.optim.RMSprop,
        },
        seed=seed,
        device="cpu",  # tiny nets: the CPU beats a GPU's launch overhead
        verbose=0,
        **kwargs,
    )


def run_sb3_dqn(
    terrain: Terrain,
    seed: int,
    wall_cap_s: float,
    max_frames: int,
    eval_every: int = 1000,
    rewards: Rewards = Rewards(),
    gamma: float = 0.9,
    off_map: str = "blocked",
    max_steps: int = 1000,
    observation: str = "vertices",
    threads: int | None = 1,
    **dqn_overrides: Any,
) -> dict[str, Any]:
    """Train SB3 DQN until its greedy path is min-energy optimal, ``wall_cap_s`` or ``max_frames``.

    ``seconds`` runs from the start of ``learn`` (oracle solve and model construction excluded)
    to the optimal evaluation, or to the stop; evaluation time is included. ``frames`` are env steps.
    ``final_*`` describe the greedy path at that point (``final_energy`` is ``None`` unless it
    reaches the goal). ``threads`` sets ``torch.set_num_threads`` (1 is far faster for these nets
    on few cores; ``None`` leaves it).
    """
    if wall_cap_s <= 0 or max_frames < 1 or eval_every < 1:
        raise HopperError("wall_cap_s must be > 0, max_frames and eval_every >= 1")
    if threads is not None:
        torch.set_num_threads(threads)
    plan = solve(terrain, rewards, gamma, off_map)
    if plan.min_energy is None:
        raise HopperError(f"terrain {terrain.name!r}: the goal cannot be reached from the start")
    oracle_energy, oracle_steps = plan.min_energy.energy, plan.min_energy.steps

    set_random_seed(seed)
    env = HopperGymEnv(terrain, rewards, off_map, max_steps, observation)
    model = make_dqn(env, seed, max_frames, gamma, **dqn_overrides)
    cb = _StopAtOptimum(env, oracle_energy, oracle_steps, eval_every, wall_cap_s)
    model.learn(total_timesteps=max_frames, callback=cb, progress_bar=False)
    elapsed = time.perf_counter() - cb.t0
    frames = int(model.num_timesteps)
    if cb.optimal_at is None and cb.last_eval_frames != frames:
        cb.evaluate()  # describe the net we stop with, not the one of the last periodic check
    if cb.optimal_at is not None:
        seconds, frames = cb.optimal_at
        stop = "optimal"
    else:
        seconds = elapsed
        stop = "wall_cap" if cb.wall_capped else "max_frames"
    g = cb.last
    assert g is not None
    return {
        "reached_optimal": cb.optimal_at is not None,
        "seconds": round(seconds, 3),
        "frames": frames,
        "final_energy": g.energy if g.outcome == "goal" else None,
        "final_steps": g.steps,
        "final_outcome": g.outcome,
        "oracle_energy": oracle_energy,
        "oracle_steps": oracle_steps,
        "stop": stop,
        "seed": seed,
        "fps": round(int(model.num_timesteps) / elapsed, 1),
        "evaluations": cb.evaluations,
        "first_goal_eval": None if cb.first_goal_eval is None
        else {"seconds": round(cb.first_goal_eval[0], 3), "frames": cb.first_goal_eval[1]},
        "first_train_goal": None if cb.first_train_goal is None
        else {"seconds": round(cb.first_train_goal[0], 3), "frames": cb.first_train_goal[1]},
    }


def measure_fps(terrain: Terrain, frames: int, seed: int = 0, threads: int = 1) -> dict[str, float]:
    """Raw frames/s: the Gym env alone (random actions), SB3 collecting only (no gradient steps:
    ``learning_starts`` beyond the run), and SB3 learning with the paper's settings."""
    torch.set_num_threads(threads)
    env = HopperGymEnv(terrain)
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 4, size=frames)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    out = {"env_only": frames / (time.perf_counter() - t0)}
    for name, over in (("sb3_collect_only", {"learning_starts": frames + 1}), ("sb3_learn", {})):
        model = make_dqn(HopperGymEnv(terrain), seed, frames, **over)
        t0 = time.perf_counter()
        model.learn(total_timesteps=frames, progress_bar=False)
        out[name] = frames / (time.perf_counter() - t0)
    return {k: round(v, 1) for k, v in out.items()}


def load_terrain(name: str, perturb: float = 0.0, perturb_seed: int = 0) -> Terrain:
    """A ``conf/terrain/<name>.yaml`` map (its defaults), optionally perturbed as §4.2.2."""
    from omegaconf import OmegaConf

    path = ROOT / "conf" / "terrain" / f"{name}.yaml"
    if not path.is_file():
        raise HopperError(f"no terrain config {path}")
    cfg = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    assert isinstance(cfg, dict)
    cfg["perturb"] = {"percent": perturb, "seed": perturb_seed}
    return make_terrain(cfg)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--terrain", default="discrete", choices=["discrete", "A", "B"])
    p.add_argument("--perturb", type=float, default=0.0, help="percent of cells perturbed (§4.2.2)")
    p.add_argument("--perturb-seed", type=int, default=0)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--cap", type=float, default=120.0, help="wall-clock cap per seed, seconds")
    p.add_argument("--max-frames", type=int, default=2_000_000)
    p.add_argument("--eval-every", type=int, default=1000)
    p.add_argument("--max-steps", type=int, default=1000, help="episode step cap")
    p.add_argument("--speed", type=int, default=0, metavar="FRAMES",
                   help="measure raw frames/s over FRAMES frames instead of training to the optimum")
    p.add_argument("--out", type=Path, default=None, help="also append the JSON lines to this file")
    args = p.parse_args(argv)
    terrain = load_terrain(args.terrain, args.perturb, args.perturb_seed)
    head = {"peer": "sb3_dqn", "terrain": args.terrain, "perturb": args.perturb,
            "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "torch_threads": 1, "sb3": sb3_version, "torch": torch.__version__}
    for seed in args.seeds:
        if args.speed:
            row = {**head, "kind": "speed", "frames": args.speed, "seed": seed,
                   **measure_fps(terrain, args.speed, seed)}
        else:
            row = {**head, "kind": "to_optimum", "cap_s": args.cap, "eval_every": args.eval_every,
                   **run_sb3_dqn(terrain, seed, args.cap, args.max_frames, args.eval_every,
                                 max_steps=args.max_steps)}
        line = json.dumps(row)
        print(line, flush=True)
        if args.out is not None:
            with args.out.open("a") as f:
                f.write(line + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
