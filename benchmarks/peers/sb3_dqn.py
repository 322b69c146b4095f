"""Peer baseline: Stable-Baselines3 DQN with the paper's Table 2 settings on a Gymnasium rover env.

The question it answers is the one a user would ask before picking our TorchRL agents: how long
does an off-the-shelf DQN, configured as the paper says, take until its greedy path is the
minimum-energy path? "Optimal" is scored by the exact oracle (Dijkstra, ``hopper_rl.oracle``),
which never feeds the learner.

    python benchmarks/peers/sb3_dqn.py --terrain discrete|A|B [--perturb 4] --seeds 0 1 --cap 120
    python benchmarks/peers/sb3_dqn.py --terrain B --until budget --max-frames 200000 --seeds 0 1 2 3 4
    python benchmarks/peers/sb3_dqn.py --terrain discrete --speed 20000    # raw frames/s

One JSON line per seed on stdout (and appended to ``--out`` if given, as each seed finishes).

The environment (``--env``): ``independent`` (the default) is
:class:`~benchmarks.peers.independent_env.IndependentHopperEnv`, the paper's rules written apart
from ``hopper_rl.env``, so a bug in our tables cannot be shared by the peer; it has only the
paper's rewards, blocked off-map moves and the ``vertices`` observation. ``tables`` is
:class:`~benchmarks.peers.gym_env.HopperGymEnv`, built from our own tables, for the readings the
independent env does not have (other rewards, ``off_map=hazard``, other observations).
``tests/test_peer_env.py`` shows the two are the same MDP on the paper's maps.

``--until optimal`` (the default) stops at the first min-energy-optimal greedy path;
``--until budget`` trains all ``--max-frames`` frames and reports the greedy path at the end, as
our own agents' tables do (``experiments/*/README.md``).

Settings (Table 2, §4.2.1): minibatch 32, replay 20000, gamma 0.9, RMSprop lr 0.0025, epsilon
1 -> 0.1 over the first 3600 frames, target copied every 300 steps, 2 hidden layers of 15 ReLU,
observation 'vertices'. The paper does not give learning_starts; 200 is our choice. What SB3 fixes
and the paper does not say: Huber (smooth L1) loss, gradient-norm clipping at 10, torch RMSprop
defaults (alpha 0.99, eps 1e-8), time-outs bootstrapped (``handle_timeout_termination``).
"""

from __future__ import annotations

import argparse
import json
import math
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
from benchmarks.peers.independent_env import IndependentHopperEnv  # noqa: E402
from hopper_rl.env.rules import Rewards  # noqa: E402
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
ENV_KINDS = ("independent", "tables")
UNTIL = ("optimal", "budget")
BEHAVIOUR_EPISODES = 100  # "behaviour" = the last 100 training episodes, as experiments/*/README.md

PeerEnv = HopperGymEnv | IndependentHopperEnv


@dataclass(frozen=True)
class Greedy:
    """A deterministic greedy rollout from the start cell."""

    outcome: str  # goal | hazard | loop (a cell came back) | cap (max_steps moves)
    steps: int
    energy: float  # minus the move rewards so far (goal/hazard bonuses excluded)
    path: list[tuple[int, int]]


def greedy_rollout(actions: np.ndarray, env: PeerEnv) -> Greedy:
    """Follow ``actions[state]`` (the greedy action of every cell) from the start, stepping
    ``env``'s own step function (so the independent env is scored by its own rules).

    Stops at a terminal move, the step cap, or a repeated cell: under a deterministic greedy
    policy a repeated cell is a loop that never ends (a blocked off-map move repeats at once).
    ``env`` is reset: pass an evaluation copy, never the env being trained on.
    """
    start = tuple(env.terrain.start)
    _, info = env.reset(options={"cell": start})
    s = int(info["state"])
    seen = {s}
    path = [start]
    energy = 0.0
    for step in range(1, env.max_steps + 1):
        _, reward, terminated, truncated, info = env.step(int(actions[s]))
        n = int(info["state"])
        path.append(tuple(info["cell"]))
        if info["reached_goal"]:
            energy -= reward - env.rewards.goal  # the move's own cost; the goal bonus is no energy
            return Greedy("goal", step, round(energy, ENERGY_DECIMALS), path)
        if terminated:  # a hazard: its penalty is no energy either
            return Greedy("hazard", step, round(energy, ENERGY_DECIMALS), path)
        energy -= reward
        if n in seen:
            return Greedy("loop", step, round(energy, ENERGY_DECIMALS), path)
        seen.add(n)
        s = n
    return Greedy("cap", env.max_steps, round(energy, ENERGY_DECIMALS), path)


def greedy_of(model: DQN, env: PeerEnv) -> Greedy:
    # SB3's own deterministic predict (argmax Q) over every cell at once: one batched forward,
    # then the rollout steps ``env`` (an evaluation copy). Touches no training RNG, so
    # evaluating does not change training.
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
    (``until="optimal"``) or at the wall cap. Also notes the first training episode that reached
    the goal (the paper's Table 3 indicator 1) and every training episode's outcome and length."""

    def __init__(
        self, eval_env: PeerEnv, oracle_energy: float, oracle_steps: int, eval_every: int,
        wall_cap_s: float, until: str = "optimal",
    ) -> None:
        super().__init__(verbose=0)
        self.env_ = eval_env
        self.oracle_energy, self.oracle_steps = oracle_energy, oracle_steps
        self.eval_every, self.wall_cap_s, self.until = eval_every, wall_cap_s, until
        self.t0 = time.perf_counter()  # reset when learning starts
        self.optimal_at: tuple[float, int] | None = None  # (seconds, frames) of the first optimal eval
        self.first_goal_eval: tuple[float, int] | None = None
        self.first_train_goal: tuple[float, int] | None = None
        self.last: Greedy | None = None
        self.last_eval_frames = -1
        self.evaluations = 0
        self.goal_evals = 0
        self.optimal_evals = 0
        self.trace: list[list[Any]] = []  # [frames, outcome, steps, energy] per evaluation
        self.episodes: list[tuple[bool, int]] = []  # (reached the goal, moves) per training episode
        self._episode_steps = 0
        self.wall_capped = False

    def _on_training_start(self) -> None:
        # The clock starts here, not at model construction: the first optimiser built in a
        # process imports torch._dynamo (2-4 s here), a one-off cost no later run pays.
        self.t0 = time.perf_counter()

    def evaluate(self) -> Greedy:
        g = greedy_of(self.model, self.env_)
        self.last, self.last_eval_frames = g, self.num_timesteps
        self.evaluations += 1
        self.goal_evals += g.outcome == "goal"
        self.optimal_evals += is_optimal(g, self.oracle_energy, self.oracle_steps)
        self.trace.append([self.num_timesteps, g.outcome, g.steps, g.energy])
        return g

    def _on_step(self) -> bool:
        info = self.locals["infos"][0]
        self._episode_steps += 1
        if self.first_train_goal is None and info.get("reached_goal"):
            self.first_train_goal = (time.perf_counter() - self.t0, self.num_timesteps)
        if self.locals["dones"][0]:  # goal, hazard or the step cap
            self.episodes.append((bool(info.get("reached_goal")), self._episode_steps))
            self._episode_steps = 0
        if self.num_timesteps % self.eval_every == 0:
            g = self.evaluate()
            now = time.perf_counter() - self.t0  # after the evaluation: its cost is part of the run
            if g.outcome == "goal" and self.first_goal_eval is None:
                self.first_goal_eval = (now, self.num_timesteps)
            if self.optimal_at is None and is_optimal(g, self.oracle_energy, self.oracle_steps):
                self.optimal_at = (now, self.num_timesteps)
                if self.until == "optimal":
                    return False
        if time.perf_counter() - self.t0 >= self.wall_cap_s:
            self.wall_capped = True
            return False
        return True


def make_env(
    kind: str, terrain: Terrain, rewards: Rewards = Rewards(), off_map: str = "blocked",
    max_steps: int = 1000, observation: str = "vertices",
) -> PeerEnv:
    """The peer's environment: ``independent`` (the paper's rules written apart from hopper_rl.env;
    only the paper's rewards, blocked off-map moves and ``vertices``) or ``tables`` (ours)."""
    if kind == "tables":
        return HopperGymEnv(terrain, rewards, off_map, max_steps, observation)
    if kind != "independent":
        raise HopperError(f"env must be one of {ENV_KINDS}, got {kind!r}")
    if rewards != Rewards() or off_map != "blocked" or observation != "vertices":
        raise HopperError("the independent env has only the paper's rewards, off_map=blocked and "
                          "observation=vertices: use env='tables' for other readings")
    env = IndependentHopperEnv(terrain, max_steps)
    # Its rewards are its own constants; the oracle scores with ours, so they must be the same.
    assert {k: getattr(env.rewards, k) for k in rewards.as_dict()} == rewards.as_dict()
    return env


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
    env: str = "independent",
    until: str = "optimal",
    **dqn_overrides: Any,
) -> dict[str, Any]:
    """Train SB3 DQN until its greedy path is min-energy optimal (``until="optimal"``), or for all
    ``max_frames`` (``until="budget"``), or to ``wall_cap_s``.

    ``seconds`` runs from the start of ``learn`` (oracle solve and model construction excluded)
    to the optimal evaluation (``until="optimal"``) or to the stop; evaluation time is included.
    ``frames`` are env steps. ``final_*`` describe the greedy path at the stop (``final_energy``
    is ``None`` unless it reaches the goal); the greedy path is also checked at the very end.
    ``behaviour_*`` are the last 100 training episodes (epsilon-greedy). ``threads`` sets
    ``torch.set_num_threads`` (1 is far faster for these nets on few cores; ``None`` leaves it).
    """
    if wall_cap_s <= 0 or max_frames < 1 or eval_every < 1:
        raise HopperError("wall_cap_s must be > 0, max_frames and eval_every >= 1")
    if until not in UNTIL:
        raise HopperError(f"until must be one of {UNTIL}, got {until!r}")
    if threads is not None:
        torch.set_num_threads(threads)
    plan = solve(terrain, rewards, gamma, off_map)
    if plan.min_energy is None:
        raise HopperError(f"terrain {terrain.name!r}: the goal cannot be reached from the start")
    oracle_energy, oracle_steps = plan.min_energy.energy, plan.min_energy.steps

    set_random_seed(seed)
    train_env = make_env(env, terrain, rewards, off_map, max_steps, observation)
    eval_env = make_env(env, terrain, rewards, off_map, max_steps, observation)
    model = make_dqn(train_env, seed, max_frames, gamma, **dqn_overrides)
    cb = _StopAtOptimum(eval_env, oracle_energy, oracle_steps, eval_every, wall_cap_s, until)
    model.learn(total_timesteps=max_frames, callback=cb, progress_bar=False)
    elapsed = time.perf_counter() - cb.t0
    frames = int(model.num_timesteps)
    stopped_at_optimum = until == "optimal" and cb.optimal_at is not None
    if not stopped_at_optimum and cb.last_eval_frames != frames:
        cb.evaluate()  # describe the net we stop with, not the one of the last periodic check
    if stopped_at_optimum:
        assert cb.optimal_at is not None
        seconds, frames = cb.optimal_at
        stop = "optimal"
    else:
        seconds = elapsed
        stop = "wall_cap" if cb.wall_capped else "max_frames"
    g = cb.last
    assert g is not None
    last = cb.episodes[-BEHAVIOUR_EPISODES:]
    return {
        "env": env,
        "until": until,
        "reached_optimal": cb.optimal_at is not None,
        "seconds": round(seconds, 3),
        "frames": frames,
        "final_energy": g.energy if g.outcome == "goal" else None,
        "final_steps": g.steps,
        "final_outcome": g.outcome,
        "final_optimal": is_optimal(g, oracle_energy, oracle_steps),
        "energy_gap": round(g.energy - oracle_energy, ENERGY_DECIMALS) if g.outcome == "goal" else None,
        "oracle_energy": oracle_energy,
        "oracle_steps": oracle_steps,
        "stop": stop,
        "seed": seed,
        "fps": round(int(model.num_timesteps) / elapsed, 1),
        "evaluations": cb.evaluations,
        "goal_evaluations": cb.goal_evals,
        "optimal_evaluations": cb.optimal_evals,
        "first_goal_eval": None if cb.first_goal_eval is None
        else {"seconds": round(cb.first_goal_eval[0], 3), "frames": cb.first_goal_eval[1]},
        "first_optimal_eval": None if cb.optimal_at is None
        else {"seconds": round(cb.optimal_at[0], 3), "frames": cb.optimal_at[1]},
        "first_train_goal": None if cb.first_train_goal is None
        else {"seconds": round(cb.first_train_goal[0], 3), "frames": cb.first_train_goal[1]},
        "episodes": len(cb.episodes),
        "train_goals": sum(ok for ok, _ in cb.episodes),
        "behaviour_episodes": len(last),
        "behaviour_success": round(sum(ok for ok, _ in last) / len(last), 4) if last else None,
        "behaviour_median_steps": float(np.median([n for _, n in last])) if last else None,
        "greedy_trace": cb.trace,
    }


def measure_fps(
    terrain: Terrain, frames: int, seed: int = 0, threads: int = 1, env_kind: str = "independent"
) -> dict[str, float]:
    """Raw frames/s: the Gym env alone (random actions), SB3 collecting only (no gradient steps:
    ``learning_starts`` beyond the run), and SB3 learning with the paper's settings."""
    torch.set_num_threads(threads)
    env = make_env(env_kind, terrain)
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
        model = make_dqn(make_env(env_kind, terrain), seed, frames, **over)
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
    # A Hydra defaults list (a typed schema for the keys) is for composition, not a generator argument.
    cfg.pop("defaults", None)
    cfg["perturb"] = {"percent": perturb, "seed": perturb_seed}
    return make_terrain(cfg)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--terrain", default="discrete", choices=["discrete", "A", "B"])
    p.add_argument("--perturb", type=float, default=0.0, help="percent of cells perturbed (§4.2.2)")
    p.add_argument("--perturb-seed", type=int, default=0)
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--cap", type=float, default=None,
                   help="wall-clock cap per seed, seconds (default: 120 with --until optimal, none with budget)")
    p.add_argument("--max-frames", type=int, default=2_000_000)
    p.add_argument("--eval-every", type=int, default=1000)
    p.add_argument("--max-steps", type=int, default=1000, help="episode step cap")
    p.add_argument("--env", default="independent", choices=ENV_KINDS,
                   help="independent: the paper's rules written apart from hopper_rl.env; tables: ours")
    p.add_argument("--until", default="optimal", choices=UNTIL,
                   help="optimal: stop at the first optimal greedy path; budget: train all --max-frames")
    p.add_argument("--speed", type=int, default=0, metavar="FRAMES",
                   help="measure raw frames/s over FRAMES frames instead of training to the optimum")
    p.add_argument("--out", type=Path, default=None, help="also append the JSON lines to this file")
    args = p.parse_args(argv)
    try:
        return _run(args)
    except HopperError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    cap = args.cap if args.cap is not None else (120.0 if args.until == "optimal" else math.inf)
    if not cap > 0:
        raise HopperError(f"--cap must be > 0, got {args.cap}")
    terrain = load_terrain(args.terrain, args.perturb, args.perturb_seed)
    head = {"peer": "sb3_dqn", "env": args.env, "terrain": args.terrain, "perturb": args.perturb,
            "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "torch_threads": 1, "sb3": sb3_version, "torch": torch.__version__}
    for seed in args.seeds:
        if args.speed:
            row = {**head, "kind": "speed", "frames": args.speed, "seed": seed,
                   **measure_fps(terrain, args.speed, seed, env_kind=args.env)}
        else:
            row = {**head, "kind": "to_optimum" if args.until == "optimal" else "budget",
                   "cap_s": None if math.isinf(cap) else cap, "eval_every": args.eval_every,
                   "max_frames": args.max_frames,
                   **run_sb3_dqn(terrain, seed, cap, args.max_frames, args.eval_every,
                                 max_steps=args.max_steps, env=args.env, until=args.until)}
        line = json.dumps(row)
        print(line, flush=True)
        if args.out is not None:
            with args.out.open("a") as f:
                f.write(line + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
