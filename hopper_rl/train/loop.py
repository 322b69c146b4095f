"""The training loop: collect -> extend -> learn -> track -> evaluate -> log -> checkpoint -> stop?

:func:`run_loop` is the algorithm; everything else is built elsewhere: the TorchRL parts in
:func:`hopper_rl.train.build.build`, the run's mutable state in
:class:`hopper_rl.train.state.RunState`, logging in :class:`hopper_rl.train.sinks.Sinks`. One
collected batch is ``env.num_envs * collector.steps_per_batch`` frames, followed by
``agent.updates_per_batch`` learning steps; the paper's agent is one rover, one frame, one update.

Why our own loop and not TorchRL's ``DQNTrainer`` (``torchrl.trainers``): driving the very same
parts, the trainer ran no faster than this loop (49 against 45 frames/s in one benchmark run,
within its noise) while doing less per frame (no accumulated Qtarget, episode tracking or greedy
evaluations), so it brings the speed goal no closer; and what a run needs between collecting and
learning (the Qtarget with the target net of the time, the episode tracker, the stopping rule)
would each be a hook per step through its generic registry. Measured in
``benchmarks/results/pipeline_overhead.md`` (DQNTrainer row).

Interruption and resume: SIGINT or SIGTERM during training (TorchRL's ``StopOnSignal``) is a
request to stop at the end of the current batch (a second one stops at once). The loop then closes
the sinks and writes a resumable ``checkpoint.pt``, and :class:`TrainingInterrupted` is raised; no
``summary.json`` is written. ``resume=true`` on the same run directory restores the state saved
with it (networks, optimiser, exploration, replay memory with its priorities, collector, rovers,
counters, random generators) and continues to ``collector.total_frames``, so an interrupted and
resumed run ends with the summary the uninterrupted run would have written (timings aside).
``checkpoint.every_frames`` adds periodic checkpoints, the fallback for a hard kill.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector
from tqdm import tqdm

from hopper_rl.agents import anneal_beta, learning_reward_postproc, weight_duplicates
from hopper_rl.agents.learning import learning_rewards
from hopper_rl.errors import HopperError
from hopper_rl.train.build import Parts, build, make_collector
from hopper_rl.train.checkpoint import (
    FORMAT,
    RESTORE_ERRORS,
    atomic_save,
    damaged,
    global_rng_state,
    load_replay,
    replay_state,
    set_global_rng_state,
    terrain_state,
)
from hopper_rl.train.checkpoint import previous_run as read_previous_run
from hopper_rl.train.evaluation import greedy_q_table, greedy_rollout, oracle_scores
from hopper_rl.train.inputs import Inputs, engine_only, prepare, validate
from hopper_rl.train.interrupt import StopOnSignal
from hopper_rl.train.sinks import EPISODES_CSV, EVALS_CSV, Sinks, check_csv_rows
from hopper_rl.train.state import RunState
from hopper_rl.train.stopping import observe, optimistic_q

# learning_reward_postproc and weight_duplicates live in hopper_rl.agents; re-exported for callers
# that import them from here.
__all__ = ["TrainingInterrupted", "learning_reward_postproc", "train", "validate", "weight_duplicates"]

CHECKPOINT = "checkpoint.pt"
SUMMARY = "summary.json"
POSTFIX_EVERY = 0.5  # seconds between progress-bar postfix updates (string formatting per frame cost 4 %)


class TrainingInterrupted(BaseException):
    """SIGINT/SIGTERM stopped training after a resumable checkpoint was written.

    A ``BaseException``, like ``KeyboardInterrupt``: a caller's ``except Exception`` (Hydra's job
    runner among them) must not swallow an interruption and go on as if the run had finished."""

    def __init__(self, signum: int, frames: int, total_frames: int, checkpoint: Path) -> None:
        self.signum, self.frames, self.total_frames, self.checkpoint = signum, frames, total_frames, checkpoint
        self.exit_code = 128 + signum  # the shell's convention: 130 for SIGINT, 143 for SIGTERM
        super().__init__(f"interrupted by {signal.Signals(signum).name} at frame {frames} of {total_frames}; "
                         f"resumable checkpoint: {checkpoint}")


def value_change(old: torch.Tensor | None, new: torch.Tensor, start: int) -> float:
    """Change of the start cell's value (max_a Q) between two evaluations. With a pessimistic Q
    table it rises whenever a better route's values reach the start, so a path that stays put
    while it is still rising has not settled."""
    return math.inf if old is None else float((new[start] - old[start]).abs())


def write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


@dataclass(frozen=True)
class Settings:
    """The numbers the loop reads per frame, read from the config once (an OmegaConf lookup costs
    microseconds, a frame of the paper's agent a few hundred)."""

    total_frames: int
    eval_every: int
    ckpt_every: int
    learning_starts: int
    learn_every: int  # agent.learn_every: learning steps only on frames that are multiples of it
    eps_per_frame: bool  # agent.eps_anneal_per=frame: ε stepped per frame once learning started
    updates_per_batch: int
    target_interval: int
    dedup: bool
    stop_when_stable: int
    value_tol: float | None
    stop_rule: str  # eval.stop_rule: stable | fixed_point (hopper_rl/train/stopping.py)
    eval_max_steps: int | None  # greedy-path cap (None: the episode cap; 0: until it ends or revisits a cell)
    gamma: float
    beta: BetaSchedule  # replay.beta -> replay.beta_end (read by anneal_beta)

    @classmethod
    def of(cls, cfg: DictConfig) -> Settings:
        a = cfg.agent
        tol = cfg.eval.get("value_tol")
        return cls(int(cfg.collector.total_frames), int(cfg.eval.every_frames), int(cfg.checkpoint.every_frames),
                   max(int(a.learning_starts), int(a.batch_size)), int(a.get("learn_every", 1)),
                   str(a.get("eps_anneal_per", "update")) == "frame", int(a.updates_per_batch),
                   int(a.target_update_interval), bool(a.get("dedup_weights", False)), int(cfg.eval.stop_when_stable),
                   None if tol is None else float(tol), str(cfg.eval.get("stop_rule", "stable")),
                   None if cfg.eval.get("max_steps") is None else int(cfg.eval.max_steps),
                   float(a.gamma), BetaSchedule.of(cfg.replay))


@dataclass(frozen=True)
class BetaSchedule:
    """``replay.beta``, ``beta_end`` and ``beta_anneal_frames`` as plain numbers, for
    :func:`hopper_rl.agents.anneal_beta` at every learning step."""

    beta: float
    beta_end: float
    beta_anneal_frames: int | None

    @classmethod
    def of(cls, replay: DictConfig) -> BetaSchedule:
        horizon = replay.get("beta_anneal_frames")
        return cls(float(replay.get("beta", 0.0)), float(replay.get("beta_end", 0.0)),
                   None if horizon is None else int(horizon))


@dataclass
class Run:
    """One training run: its config, parts, state and where it writes."""

    cfg: DictConfig
    settings: Settings
    run_dir: Path
    run_name: str
    inputs: Inputs
    parts: Parts
    state: RunState
    stop: StopOnSignal
    t0: float = 0.0
    collector: Collector | None = None
    upper: torch.Tensor | None = None  # eval.stop_rule=fixed_point: optimistic Q* of untried moves


    def elapsed(self) -> float:
        return time.perf_counter() - self.t0


# -- the algorithm ----------------------------------------------------------------------------------
def learn(run: Run, new_frames: int = 1) -> None:
    """``agent.updates_per_batch`` learning steps: sample, DQN loss, RMSprop (or the agent's
    optimiser), PER priorities |TD error| (Eq. 16), target copy every K steps, ε annealed.

    Cadence (``agent.learn_every`` = n): once the memory holds ``learning_starts`` transitions,
    only batches that reach a multiple of n frames learn (one rover: frames n, 2n, ...; n = 1
    every batch). ε steps once per learning step (EGreedyModule's schedule, ``eps_anneal_steps``
    counts updates), or with ``agent.eps_anneal_per=frame`` once per frame collected from then on,
    so the schedule stays the same in frames whatever the cadence."""
    parts, s, p = run.parts, run.settings, run.state.progress
    if len(parts.buffer) < s.learning_starts:
        return
    if s.eps_per_frame:
        parts.explore.step(new_frames)
    if p.frames // s.learn_every == (p.frames - new_frames) // s.learn_every:
        return  # no multiple of learn_every in this batch's frames
    if parts.prioritized:
        anneal_beta(parts.buffer, s.beta, p.frames, s.total_frames)
    for _ in range(s.updates_per_batch):
        sample = parts.buffer.sample()
        if s.dedup:
            weight_duplicates(sample, run.inputs.terrain.width)
        loss = parts.loss(sample)["loss"]
        parts.optim.zero_grad(set_to_none=True)
        loss.backward()
        parts.optim.step()
        if parts.prioritized:
            # DQNLoss writes the squared TD error; the paper's priority is |TD error| (Eq. 16)
            sample.set("td_error", sample.get("td_error").sqrt())
            parts.buffer.update_tensordict_priority(sample)
        parts.target_updater.step()
        if not s.eps_per_frame:
            parts.explore.step()
        p.updates += 1
        if p.updates % s.target_interval == 0:  # HardUpdate copied on this call
            parts.target_values.sync()
        p.loss_sum += float(loss.detach())


def run_loop(run: Run, sinks: Sinks) -> None:
    """Collect -> extend -> learn -> track -> evaluate -> log -> checkpoint -> stop?"""
    parts, s, st, stop = run.parts, run.settings, run.state, run.stop
    p, n = st.progress, parts.env.batch_size[0]
    goal = torch.tensor(run.inputs.terrain.goal)
    bar = tqdm(total=s.total_frames, initial=p.frames, unit="frame", disable=not run.cfg.progress,
               dynamic_ncols=True, mininterval=0.5 if sys.stderr.isatty() else 10.0)
    next_postfix = 0.0
    for batch in run.collector:
        # -- store the new frames, and score them with the target net of the time (Qtarget) -----
        parts.buffer.extend(batch.select(*parts.keys).reshape(-1))
        nxt = batch.get("next")
        terminated = nxt.get("terminated").squeeze(-1)
        qtarget = parts.target_values(nxt.get(parts.reward_key).squeeze(-1), nxt.get("observation"), terminated)
        success = terminated & (nxt.get("cell") == goal).all(-1)
        frames_at = [p.frames + n * (t + 1) for t in range(batch.shape[1])]
        p.frames += batch.numel()
        if st.model is not None:  # the fixed-point stopping rule's record of tried moves
            observe(st.model, batch, parts.reward_key, run.inputs.terrain.width)
        learn(run, batch.numel())
        # -- per-episode metrics --------------------------------------------------------------------
        rows = st.tracker.update(nxt.get("reward").squeeze(-1), nxt.get("done").squeeze(-1), success, qtarget,
                                 nxt.get("cell")[0].tolist(), frames_at, run.elapsed(), float(parts.explore.eps),
                                 p.loss_sum, p.updates)
        if rows:
            st.add_episodes(rows)
            sinks.episodes(rows)
        # -- greedy evaluation, stopping rule, checkpoints ------------------------------------------
        if p.frames >= p.next_eval:
            p.next_eval = (p.frames // s.eval_every + 1) * s.eval_every
            st.stopped_early = should_stop(run, evaluate(run, sinks))
        bar.update(batch.numel())
        if bar.n >= s.total_frames or time.perf_counter() >= next_postfix:
            next_postfix = time.perf_counter() + POSTFIX_EVERY
            recent = p.recent_success
            bar.set_postfix(fps=f"{p.frames / max(run.elapsed(), 1e-9):.0f}", ep=st.tracker.episodes,
                            succ=f"{np.mean(recent) if recent else 0:.2f}", eps=f"{float(parts.explore.eps):.2f}",
                            refresh=False)
        if st.stopped_early or (stop.requested and p.frames < s.total_frames):
            break
        if s.ckpt_every and p.frames >= p.next_checkpoint and p.frames < s.total_frames:
            p.next_checkpoint = (p.frames // s.ckpt_every + 1) * s.ckpt_every
            save(run, "periodic")
    # From here on a signal no longer stops anything: finishing takes less time than aborting.
    stop.saving = True
    bar.close()
    if stop.requested and p.frames < s.total_frames and not st.stopped_early:
        save(run, "interrupted")
        raise TrainingInterrupted(stop.signum, p.frames, s.total_frames, run.run_dir / CHECKPOINT)


def should_stop(run: Run, q_table: torch.Tensor) -> bool:
    """The stopping rule (``eval.stop_rule``), after an evaluation. ``stable``: the greedy path
    (and, with ``value_tol``, the start's value) unchanged for ``stop_when_stable`` evaluations (0:
    never). ``fixed_point``: the greedy path reaches the goal and Q is a Bellman fixed point over
    every move a path from the start can make, all of them tried (:mod:`hopper_rl.train.stopping`)."""
    s, st = run.settings, run.state
    if s.stop_rule == "fixed_point":
        terrain = run.inputs.terrain
        st.fixed_point = st.model.check(q_table, s.gamma, terrain.index(terrain.start), run.upper)
        return bool(st.greedy.reached) and st.fixed_point.holds(s.value_tol)
    return bool(s.stop_when_stable) and st.convergence.settled_for(s.value_tol) >= s.stop_when_stable


def untried_bound(parts: Parts, agent: DictConfig, terrain: Any, gamma: float) -> torch.Tensor | None:
    """Upper bounds on Q* of moves not yet tried (:func:`hopper_rl.train.stopping.optimistic_q`),
    from the reward the agent learns from; None where no such bound holds (γ < 1, or a move that
    costs nothing): then the fixed-point rule waits until every reachable move has been tried."""
    rewards = learning_rewards(parts.env.rewards, agent) or parts.env.rewards
    step = max(rewards.walk, rewards.roll, rewards.hop)
    if gamma != 1.0 or not step < 0:
        return None
    if terrain.cost_scale is not None:  # gravity-scaled costs: the cheapest move is on the weakest gravity
        step *= float(np.min(terrain.cost_scale))
    return optimistic_q(terrain.height, terrain.width, terrain.goal, step, rewards.goal)


def evaluate(run: Run, sinks: Sinks) -> torch.Tensor:
    """The greedy path of the current Q network, scored against the oracle; logged. Returns the
    Q table it was read from."""
    st, env, terrain, plan = run.state, run.parts.env, run.inputs.terrain, run.inputs.plan
    q_table = greedy_q_table(run.parts.qnet, env)
    cap = run.settings.eval_max_steps
    greedy = greedy_rollout(q_table, env, run.settings.gamma,
                            max_steps=terrain.levels.size if cap == 0 else cap)
    new_values = q_table.max(-1).values
    change = value_change(st.values, new_values, terrain.index(terrain.start))
    st.greedy, st.values = greedy, new_values
    gap = None if greedy.energy is None else round(greedy.energy - plan.min_energy.energy, 9)
    row = {"episode": st.tracker.episodes, "frames": st.progress.frames, "seconds": round(run.elapsed(), 3),
           "reached": int(greedy.reached), "energy": greedy.energy, "steps": greedy.steps,
           "discounted_return": greedy.discounted_return, "energy_gap": gap, "value_change": change,
           "path": json.dumps([list(c) for c in greedy.path])}
    st.convergence.add({**row, "path": greedy.path, "reached": greedy.reached})
    sinks.evaluation(row, greedy.path, greedy.reached)
    return q_table


# -- checkpoints ------------------------------------------------------------------------------------
def save(run: Run, status: str, summary: dict | None = None) -> None:
    """``checkpoint.pt``, atomically; unfinished ones hold everything a resume restores."""
    parts, st, p = run.parts, run.state, run.state.progress
    p.elapsed = run.elapsed()
    resume = None if status == "finished" else {
        **st.state_dict(), "explore": parts.explore.state_dict(),
        "target_counter": int(parts.target_updater.counter), "replay": replay_state(parts.buffer),
        "collector": run.collector.state_dict(),
        "env": {"state": parts.env.state.clone(), "steps": parts.env.steps.clone(), "rng": parts.env.rng.get_state()},
        "rng": global_rng_state(),
        "csv_rows": {"episodes": st.tracker.episodes, "evals": len(st.convergence.evals)},
    }
    atomic_save({
        "format": FORMAT, "config": OmegaConf.to_container(run.cfg, resolve=True),
        "qnet": parts.qnet.state_dict(), "target": parts.loss.target_value_network_params.state_dict(),
        "optimizer": parts.optim.state_dict(), "epsilon": float(parts.explore.eps), "frames": p.frames,
        "episodes": st.tracker.episodes, "obs_dim": parts.obs_dim, "terrain": terrain_state(run.inputs.terrain),
        "status": status, "signal": run.stop.signal_name, "summary": summary, "resume": resume,
    }, run.run_dir / CHECKPOINT)


def restore(parts: Parts, state: RunState, ckpt: dict, run_dir: Path) -> None:
    """Put a fresh build back where the checkpoint left it (but the collector and the generators:
    :func:`restore_collection`). Nothing is written before this succeeds."""
    resume = ckpt["resume"]
    try:
        parts.qnet.load_state_dict(ckpt["qnet"])
        parts.loss.load_target_state_dict(ckpt["target"])
        parts.target_values.sync()
        parts.optim.load_state_dict(ckpt["optimizer"])
        parts.explore.load_state_dict(resume["explore"])
        parts.target_updater.counter = int(resume["target_counter"])
        load_replay(parts.buffer, resume["replay"])
        state.load_state_dict(resume)
    except RESTORE_ERRORS as exc:  # e.g. a checkpoint from another version of the code
        raise damaged(run_dir / CHECKPOINT, exc) from None
    state.progress.resumes += 1


def restore_collection(run: Run, resume: dict) -> None:
    """The collector's counters, the environment's generator and the global ones, last: building
    the parts drew from them."""
    try:
        run.collector.load_state_dict(resume["collector"])
        run.parts.env.rng.set_state(resume["env"]["rng"])
        set_global_rng_state(resume["rng"])
    except RESTORE_ERRORS as exc:
        raise damaged(run.run_dir / CHECKPOINT, exc) from None


# -- a run, start to summary ------------------------------------------------------------------------
def previous_run(cfg: DictConfig, run_dir: Path, inputs: Inputs) -> dict | None:
    """The checkpoint this run continues from (``resume=true``), or None for a fresh start
    (:func:`hopper_rl.train.checkpoint.previous_run`)."""
    return read_previous_run(cfg, run_dir / CHECKPOINT, inputs.terrain)


def finished_summary(ckpt: dict, run_dir: Path) -> dict:
    """``resume=true`` on a finished run: its summary, rewritten if it was lost."""
    print(f"resume: the run in {run_dir} has finished; nothing to do", file=sys.stderr)
    summary = ckpt.get("summary")
    if summary is None:  # a checkpoint from before resume support: its summary.json is the record
        try:
            return json.loads((run_dir / SUMMARY).read_text())
        except (OSError, ValueError):
            raise HopperError(f"{run_dir}: finished checkpoint without a readable {SUMMARY}") from None
    if not (run_dir / SUMMARY).exists():  # killed between the final checkpoint and the summary
        write_json(run_dir / SUMMARY, summary)
    return summary


def train(cfg: DictConfig, run_dir: Path, run_name: str = "run", inputs: Inputs | None = None) -> dict:
    """Train one agent; writes episodes.csv, evals.csv, checkpoint.pt, summary.json into run_dir.

    ``inputs`` is :func:`hopper_rl.train.inputs.prepare`'s result when the caller checked them
    already. With ``resume=true`` it continues the run in ``run_dir`` (see the module docstring);
    on SIGINT/SIGTERM it raises :class:`TrainingInterrupted` after writing a checkpoint."""
    inputs = inputs or prepare(cfg)
    if engine_only(cfg):  # readings this loop does not run: refused by name, never ignored
        raise HopperError(f"the single-seed loop does not support {', '.join(engine_only(cfg))}; "
                          "train with the engine (hopper_rl.train.engine)")
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt = previous_run(cfg, run_dir, inputs)
    if ckpt is not None and ckpt.get("status", "finished") == "finished":
        return finished_summary(ckpt, run_dir)
    if ckpt is None:
        # A fresh run in a used directory: the old run's summary and resumed recordings would
        # otherwise sit beside this run's files as if they were its results.
        for stale in [run_dir / SUMMARY, *run_dir.glob("*.resume*.rrd")]:
            stale.unlink(missing_ok=True)
    with StopOnSignal() as stop:
        return start(cfg, run_dir, run_name, inputs, ckpt, stop)


def start(cfg: DictConfig, run_dir: Path, run_name: str, inputs: Inputs, ckpt: dict | None,
          stop: StopOnSignal) -> dict:
    """Build (and restore), run the loop, write the summary."""
    torch.manual_seed(int(cfg.seed))
    np.random.seed(int(cfg.seed))
    settings = Settings.of(cfg)
    parts = build(cfg, inputs)
    state = RunState(parts.env.batch_size[0], inputs.terrain.start, settings.eval_every, settings.ckpt_every,
                     cells=inputs.terrain.levels.size if settings.stop_rule == "fixed_point" else None)
    resume = None if ckpt is None else ckpt["resume"]
    if resume is not None:
        restore(parts, state, ckpt, run_dir)
    run = Run(cfg, settings, run_dir, run_name, inputs, parts, state, stop)
    if settings.stop_rule == "fixed_point":
        run.upper = untried_bound(parts, cfg.agent, inputs.terrain, settings.gamma)
    rovers = None if resume is None else {"state": resume["env"]["state"], "steps": resume["env"]["steps"]}
    run.collector = make_collector(parts, settings.total_frames, rovers)
    sinks = None
    try:
        if resume is not None:
            restore_collection(run, resume)
            rows = {EPISODES_CSV: int(resume["csv_rows"]["episodes"]), EVALS_CSV: int(resume["csv_rows"]["evals"])}
            check_csv_rows(run_dir, rows)
        sinks = Sinks(cfg, run_dir, run_name, inputs.terrain, inputs.plan.min_energy.path, state.progress.resumes,
                      None if resume is None else rows)
        run.t0 = time.perf_counter() - state.progress.elapsed  # seconds columns continue across resumes
        run_loop(run, sinks)
        wall = run.elapsed()
        if not state.convergence.evals or state.convergence.evals[-1]["frames"] != state.progress.frames:
            evaluate(run, sinks)
    finally:
        run.collector.shutdown()
        if sinks is not None:
            sinks.close()
    summary = summarize(run, wall)
    save(run, "finished", summary)
    write_json(run_dir / SUMMARY, summary)
    return summary


def summarize(run: Run, wall: float) -> dict:
    cfg, st, p, plan = run.cfg, run.state, run.state.progress, run.inputs.plan
    greedy = st.greedy
    return {
        "run_name": run.run_name, "terrain": run.inputs.terrain.name, "agent": str(cfg.agent.name),
        "replay": str(cfg.replay.kind), "seed": int(cfg.seed),
        "frames": p.frames, "episodes": st.tracker.episodes, "updates": p.updates,
        "wall_seconds": round(wall, 3), "frames_per_second": round(p.frames / max(wall, 1e-9), 1),
        "stopped_early": st.stopped_early,
        "first_success": p.first_success,
        "converged_episode": st.convergence.converged_episode(),
        **oracle_scores(greedy, plan),
        "resumes": p.resumes,
        # eval.stop_rule=fixed_point: what the last check found (null for the stable rule)
        "stop_rule": run.settings.stop_rule,
        "fixed_point": None if st.fixed_point is None else asdict(st.fixed_point),
    }
