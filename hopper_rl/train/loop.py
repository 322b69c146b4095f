"""The training loop: terrain -> environment -> collector -> replay -> loss -> logger, top to bottom.

Everything is a TorchRL part instantiated from the config: the batched ``HopperEnv``, a
``Collector`` running an ε-greedy ``QValueActor``, a (prioritized) ``TensorDictReplayBuffer``,
``DQNLoss`` with ``HardUpdate``. One collected batch is ``env.num_envs * collector.steps_per_batch``
frames, followed by ``agent.updates_per_batch`` learning steps; the paper's agent is one rover,
one frame, one update.

Interruption and resume: SIGINT or SIGTERM during training is turned into a request to stop at
the end of the current batch (a second one stops at once). The loop then closes the CSV logs and
the recording and writes a resumable ``checkpoint.pt``, and :class:`TrainingInterrupted` is
raised; no ``summary.json`` is written. ``resume=true`` on the same run directory restores the
state saved with it (networks, optimiser, exploration, replay memory with its priorities, rovers,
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
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import FrameType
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
from hopper_rl.env import make_env
from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.env.rules import Rewards, transition_table
from hopper_rl.errors import HopperError
from hopper_rl.record import make_recorder
from hopper_rl.train.checkpoint import (
    FORMAT,
    atomic_save,
    config_changes,
    global_rng_state,
    load_checkpoint,
    load_replay,
    replay_state,
    set_global_rng_state,
    terrain_state,
)
from hopper_rl.train.evaluation import greedy_q_table, greedy_rollout
from hopper_rl.train.inputs import Inputs, prepare, validate
from hopper_rl.train.metrics import (
    EPISODE_FIELDS,
    EVAL_FIELDS,
    Convergence,
    CsvLog,
    EpisodeTracker,
    csv_row_count,
    read_episode_rows,
    read_eval_rows,
    truncate_csv,
)

__all__ = ["TrainingInterrupted", "train", "validate"]

CHECKPOINT = "checkpoint.pt"
SUMMARY = "summary.json"
SIGNALS = (signal.SIGINT, signal.SIGTERM)


class TrainingInterrupted(BaseException):
    """SIGINT/SIGTERM stopped training after a resumable checkpoint was written.

    A ``BaseException``, like ``KeyboardInterrupt``: a caller's ``except Exception`` (Hydra's job
    runner among them) must not swallow an interruption and go on as if the run had finished."""

    def __init__(self, signum: int, frames: int, total_frames: int, checkpoint: Path) -> None:
        self.signum, self.frames, self.total_frames, self.checkpoint = signum, frames, total_frames, checkpoint
        self.exit_code = 128 + signum  # the shell's convention: 130 for SIGINT, 143 for SIGTERM
        super().__init__(f"interrupted by {signal.Signals(signum).name} at frame {frames} of {total_frames}; "
                         f"resumable checkpoint: {checkpoint}")


class StopOnSignal:
    """While active, the first SIGINT/SIGTERM only sets :attr:`signum`; the loop stops at the end of
    its batch, where the state is consistent enough to checkpoint. A second signal stops at once
    (``KeyboardInterrupt`` / ``SystemExit(128 + signum)``), unless the checkpoint is being written:
    :attr:`saving` makes signals wait for it (it takes well under a second).

    Handlers can only be installed from the main thread; elsewhere this does nothing."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.saving = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        # No printing here: a write to stderr while the main thread is inside one (tqdm) raises
        # "reentrant call"; the entry point reports the interruption afterwards.
        if self.signum is None or self.saving:
            self.signum = self.signum or signum
            return
        self.__exit__()
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        sys.exit(128 + signum)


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


@dataclass
class Progress:
    """The loop's counters; saved with every resumable checkpoint."""

    frames: int = 0
    updates: int = 0
    loss_sum: float = 0.0
    next_eval: int = 0
    next_checkpoint: int = 0
    first_success: dict | None = None
    recent_success: list[int] = field(default_factory=list)
    elapsed: float = 0.0  # training wall seconds before this segment
    resumes: int = 0  # how many times this run has been resumed


def previous_run(cfg: DictConfig, run_dir: Path, inputs: Inputs) -> dict | None:
    """The checkpoint this run continues from (``resume=true``), or None for a fresh start.

    A fresh start refuses a directory holding an unfinished run, so forgetting ``resume=true``
    cannot overwrite a night's work; it may overwrite a finished run (as before)."""
    path = run_dir / CHECKPOINT
    resume = bool(cfg.get("resume", False))
    if not path.exists():
        if resume:
            print(f"resume: no {CHECKPOINT} in {run_dir}; starting from the beginning", file=sys.stderr)
        return None
    try:
        ckpt = load_checkpoint(path)
    except HopperError:
        if resume:
            raise
        return None  # a fresh run replaces whatever that file was
    status = ckpt.get("status", "finished")  # checkpoints from before resume support are final ones
    if not resume:
        if status != "finished":
            raise HopperError(f"{path} holds an unfinished run ({status} at frame {ckpt.get('frames')}): add "
                              f"resume=true to continue it, or choose another hydra.run.dir")
        return None
    current = OmegaConf.to_container(cfg, resolve=True)
    changes = config_changes(ckpt["config"], current)
    if changes:
        shown = "; ".join(changes[:3]) + (f"; and {len(changes) - 3} more" if len(changes) > 3 else "")
        raise HopperError(f"cannot resume {path}: settings differ from the checkpoint's ({shown})")
    if ckpt["terrain"] != terrain_state(inputs.terrain):
        raise HopperError(f"cannot resume {path}: the terrain differs from the checkpoint's (map file changed?)")
    if status != "finished" and not isinstance(ckpt.get("resume"), dict):
        raise HopperError(f"{path}: damaged checkpoint: no resume state")
    return ckpt


def train(cfg: DictConfig, run_dir: Path, run_name: str = "run", inputs: Inputs | None = None) -> dict:
    """Train one agent; writes episodes.csv, evals.csv, checkpoint.pt, summary.json into run_dir.

    ``inputs`` is :func:`hopper_rl.train.inputs.prepare`'s result when the caller checked them
    already. With ``resume=true`` it continues the run in ``run_dir`` (see the module docstring);
    on SIGINT/SIGTERM it raises :class:`TrainingInterrupted` after writing a checkpoint."""
    inputs = inputs or prepare(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt = previous_run(cfg, run_dir, inputs)
    if ckpt is not None and ckpt.get("status", "finished") == "finished":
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
    if ckpt is None:
        # A fresh run in a used directory: the old run's summary and resumed recordings would
        # otherwise sit beside this run's files as if they were its results.
        for stale in [run_dir / SUMMARY, *run_dir.glob("*.resume*.rrd")]:
            stale.unlink(missing_ok=True)
    with StopOnSignal() as stop:
        return _train(cfg, run_dir, run_name, inputs, ckpt, stop)


def _train(cfg: DictConfig, run_dir: Path, run_name: str, inputs: Inputs, ckpt: dict | None,
           stop: StopOnSignal) -> dict:
    torch.manual_seed(int(cfg.seed))
    np.random.seed(int(cfg.seed))
    resume: dict | None = None if ckpt is None else ckpt["resume"]

    # -- terrain and the oracle's answer (scoring only; the agent never sees it) --------------
    terrain, plan = inputs.terrain, inputs.plan
    gamma = float(cfg.agent.gamma)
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
    eval_every = int(cfg.eval.every_frames)
    ckpt_every = int(cfg.checkpoint.every_frames)
    frames_per_batch = env.batch_size[0] * int(cfg.collector.steps_per_batch)
    tracker = EpisodeTracker(env.batch_size[0], terrain.start)
    convergence = Convergence()
    progress = Progress(next_eval=eval_every, next_checkpoint=ckpt_every)
    greedy = None
    values: torch.Tensor | None = None  # V = max_a Q per cell at the last evaluation

    if resume is not None:
        try:
            qnet.load_state_dict(ckpt["qnet"])
            loss_fn.target_value_network_params.load_state_dict(ckpt["target"])
            target_values.sync()
            optim.load_state_dict(ckpt["optimizer"])
            explore.load_state_dict(resume["explore"])
            target_updater.counter = int(resume["target_counter"])
            load_replay(buffer, resume["replay"])
            tracker.load_state_dict(resume["tracker"])
            convergence.evals = list(resume["evals"])
            values, greedy = resume["values"], resume["greedy"]
            progress = Progress(**resume["progress"])
        except (KeyError, RuntimeError, TypeError, ValueError, AttributeError) as exc:
            # e.g. a checkpoint from another version of the code: nothing is written before this
            first = str(exc).split("\n")[0]
            raise HopperError(f"cannot resume {run_dir / CHECKPOINT}: damaged or incompatible checkpoint "
                              f"({type(exc).__name__}: {first})") from None
        progress.resumes += 1

    collector = Collector(env, policy, postproc=postproc, frames_per_batch=frames_per_batch,
                          total_frames=total_frames - progress.frames, auto_register_policy_transforms=False)
    if resume is not None:
        # The collector reset every rover when it was built; put them back where they were, with
        # the observation it would feed the policy next (its carrier), so episodes in flight go on.
        try:
            env.state.copy_(resume["env"]["state"])
            env.steps.copy_(resume["env"]["steps"])
            env.rng.set_state(resume["env"]["rng"])
            collector._carrier.update(resume["env"]["carrier"])  # TorchRL 0.15's name for it
            # Last: building the parts above drew from the global generators.
            set_global_rng_state(resume["rng"])
            logs = {run_dir / "episodes.csv": int(resume["csv_rows"]["episodes"]),
                    run_dir / "evals.csv": int(resume["csv_rows"]["evals"])}
        except (KeyError, RuntimeError, TypeError, ValueError, AttributeError) as exc:
            collector.shutdown()
            first = str(exc).split("\n")[0]
            raise HopperError(f"cannot resume {run_dir / CHECKPOINT}: damaged or incompatible checkpoint "
                              f"({type(exc).__name__}: {first})") from None
        # Rows logged after this checkpoint (a hard kill after a periodic one) are about to be
        # replayed: drop them so every episode appears once. Both logs are checked before either
        # is changed.
        try:
            short = [f"{p.name} has {csv_row_count(p)} rows, the checkpoint {n}" for p, n in logs.items()
                     if csv_row_count(p) < n]
        except OSError as exc:
            short = [str(exc)]
        if short:
            collector.shutdown()
            raise HopperError(f"cannot resume: the run's CSV logs do not match its checkpoint ({'; '.join(short)})")
        for path, n in logs.items():
            truncate_csv(path, n)

    # -- logging ----------------------------------------------------------------------------------
    record_cfg = OmegaConf.to_container(cfg.record, resolve=True)
    if progress.resumes:
        # One file per segment: a finished .rrd cannot be appended to. Each resumed file replays
        # the episode metrics and greedy evaluations logged so far, so the newest one shows the
        # whole run (training trajectories before the resume are only in the earlier files).
        rrd = Path(str(record_cfg.get("path") or "recording.rrd"))
        record_cfg["path"] = str(rrd.with_name(f"{rrd.stem}.resume{progress.resumes}{rrd.suffix}"))
    recorder = make_recorder(record_cfg, run_dir, run_name)
    episodes_log = evals_log = None
    try:
        recorder.start(terrain, plan.min_energy.path)
        if progress.resumes:
            for row in read_eval_rows(run_dir / "evals.csv"):
                recorder.log_greedy(row["episode"], row["frames"], row["path"], row["reached"], row["energy"])
            recorder.log_episodes(read_episode_rows(run_dir / "episodes.csv"))
        episodes_log = CsvLog(run_dir / "episodes.csv", EPISODE_FIELDS, append=resume is not None)
        evals_log = CsvLog(run_dir / "evals.csv", EVAL_FIELDS, append=resume is not None)
        goal = torch.tensor(terrain.goal)
        bar = tqdm(total=total_frames, initial=progress.frames, unit="frame", disable=not cfg.progress,
                   dynamic_ncols=True, mininterval=0.5 if sys.stderr.isatty() else 10.0)
        stopped_early = False
        t0 = time.perf_counter() - progress.elapsed  # seconds columns continue across resumes

        def evaluate() -> None:
            nonlocal greedy, values
            q_table = greedy_q_table(qnet, env)
            greedy = greedy_rollout(q_table, env, gamma)
            new_values = q_table.max(-1).values
            change = value_change(values, new_values, terrain.index(terrain.start))
            values = new_values
            gap = None if greedy.energy is None else round(greedy.energy - plan.min_energy.energy, 9)
            row = {"episode": tracker.episodes, "frames": progress.frames,
                   "seconds": round(time.perf_counter() - t0, 3),
                   "reached": int(greedy.reached), "energy": greedy.energy, "steps": greedy.steps,
                   "discounted_return": greedy.discounted_return, "energy_gap": gap,
                   "value_change": change, "path": json.dumps([list(c) for c in greedy.path])}
            convergence.add({**row, "path": greedy.path, "reached": greedy.reached})
            evals_log.write([row])
            recorder.log_greedy(tracker.episodes, progress.frames, greedy.path, greedy.reached, greedy.energy)

        def checkpoint(status: str, summary: dict | None = None) -> None:
            progress.elapsed = time.perf_counter() - t0
            state = None if status == "finished" else {
                "progress": asdict(progress), "explore": explore.state_dict(),
                "target_counter": int(target_updater.counter), "replay": replay_state(buffer),
                "tracker": tracker.state_dict(), "evals": list(convergence.evals), "values": values,
                "greedy": greedy,
                "env": {"state": env.state.clone(), "steps": env.steps.clone(), "rng": env.rng.get_state(),
                        "carrier": collector._carrier.clone()},
                "rng": global_rng_state(),
                "csv_rows": {"episodes": tracker.episodes, "evals": len(convergence.evals)},
            }
            atomic_save({
                "format": FORMAT, "config": OmegaConf.to_container(cfg, resolve=True),
                "qnet": qnet.state_dict(), "target": loss_fn.target_value_network_params.state_dict(),
                "optimizer": optim.state_dict(), "epsilon": float(explore.eps), "frames": progress.frames,
                "episodes": tracker.episodes, "obs_dim": obs_dim, "terrain": terrain_state(terrain),
                "status": status, "signal": None if stop.signum is None else signal.Signals(stop.signum).name,
                "summary": summary, "resume": state,
            }, run_dir / CHECKPOINT)

        for batch in collector:
            # -- store the new frames, and score them for the accumulated Qtarget ----------------
            flat = batch.reshape(-1)
            buffer.extend(flat)
            nxt = batch["next"]
            qtarget = target_values(nxt[reward_key].squeeze(-1), nxt["observation"], nxt["terminated"].squeeze(-1))
            done = nxt["done"].squeeze(-1)
            success = nxt["terminated"].squeeze(-1) & (nxt["cell"] == goal).all(-1)
            frames_at = [progress.frames + env.batch_size[0] * (t + 1) for t in range(batch.shape[1])]
            progress.frames += batch.numel()
            frames = progress.frames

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
                    progress.updates += 1
                    if progress.updates % target_interval == 0:  # HardUpdate copied on this call
                        target_values.sync()
                    progress.loss_sum += float(loss.detach())

            # -- per-episode metrics -----------------------------------------------------------
            elapsed = time.perf_counter() - t0
            rows = tracker.update(nxt["reward"].squeeze(-1), done, success, qtarget,
                                  nxt["cell"][0].tolist(), frames_at, elapsed,
                                  float(explore.eps), progress.loss_sum, progress.updates)
            for row in rows:
                trajectory = row.pop("_trajectory", None)
                if trajectory is not None:
                    recorder.log_trajectory(row["episode"], row["frames"], trajectory)
                progress.recent_success = (progress.recent_success + [row["success"]])[-100:]
                if row["success"] and progress.first_success is None:
                    progress.first_success = {"frames": row["frames"], "episode": row["episode"],
                                              "seconds": row["seconds"]}
            if rows:
                episodes_log.write(rows)
                recorder.log_episodes(rows)

            # -- greedy evaluation, stopping rule, checkpoints ----------------------------------
            if frames >= progress.next_eval:
                progress.next_eval = (frames // eval_every + 1) * eval_every
                evaluate()
                k = int(cfg.eval.stop_when_stable)
                if k and convergence.settled_for(cfg.eval.get("value_tol")) >= k:
                    stopped_early = True
            recent = progress.recent_success
            bar.update(batch.numel())
            bar.set_postfix(fps=f"{frames / max(elapsed, 1e-9):.0f}", ep=tracker.episodes,
                            succ=f"{np.mean(recent) if recent else 0:.2f}",
                            eps=f"{float(explore.eps):.2f}", refresh=False)
            if stopped_early:
                break
            if stop.signum is not None and frames < total_frames:
                break
            if ckpt_every and frames >= progress.next_checkpoint and frames < total_frames:
                progress.next_checkpoint = (frames // ckpt_every + 1) * ckpt_every
                checkpoint("periodic")
        # From here on a signal no longer stops anything: finishing takes less time than aborting.
        stop.saving = True
        frames = progress.frames
        if stop.signum is not None and frames < total_frames and not stopped_early:
            checkpoint("interrupted")  # before shutdown(), which drops the collector's carrier
            collector.shutdown()
            bar.close()
            raise TrainingInterrupted(stop.signum, frames, total_frames, run_dir / CHECKPOINT)
        collector.shutdown()
        bar.close()

        wall = time.perf_counter() - t0
        if not convergence.evals or convergence.evals[-1]["frames"] != frames:
            evaluate()
    finally:
        for log in (episodes_log, evals_log):
            if log is not None:
                log.close()
        recorder.close()

    summary = {
        "run_name": run_name, "terrain": terrain.name, "agent": str(cfg.agent.name),
        "replay": str(cfg.replay.kind), "seed": int(cfg.seed),
        "frames": frames, "episodes": tracker.episodes, "updates": progress.updates,
        "wall_seconds": round(wall, 3), "frames_per_second": round(frames / max(wall, 1e-9), 1),
        "stopped_early": stopped_early,
        "first_success": progress.first_success,
        "converged_episode": convergence.converged_episode(),
        "greedy": greedy.to_json(),
        # min-energy optimal: the oracle's energy; steps_ratio says how close to its fewest steps
        "optimal": bool(greedy.reached and greedy.energy is not None
                        and math.isclose(greedy.energy, plan.min_energy.energy, abs_tol=1e-9)),
        "steps_ratio": round(greedy.steps / plan.min_energy.steps, 4) if greedy.reached else None,
        "oracle": oracle,
        "resumes": progress.resumes,
    }
    checkpoint("finished", summary)
    write_json(run_dir / SUMMARY, summary)
    return summary
