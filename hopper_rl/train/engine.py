"""The training engine: K independent agents of the paper's family trained in lockstep, K >= 1.

``python -m hopper_rl.run -m +exp=terrainB seed='range(16)' hydra/launcher=vectorized`` hands the
sweep's jobs to :func:`train_group` (through the launcher plugin in ``hydra_plugins/``) as groups
of K agents. Each job keeps its own run directory with the files a single run writes
(``summary.json``, ``episodes.csv``, ``evals.csv``, ``checkpoint.pt``, ``recording.rrd``).

A frame, once for all K agents (:meth:`_GroupRun.loop`):

    draws      each agent's uniforms from its own torch.Generator (a block of frames at a time)
    act        ε-greedy on the stacked Q network (hopper_rl.agents.group.StackedQNet)
    step       every rover through its job's HopperEnv transition table (Rovers)
    store      GroupReplayBuffer.add: one looked-up transition row per agent (TorchRL ReplayBuffer)
    learn      GroupReplayBuffer.sample_from -> GroupDQNLoss.terms (TorchRL DQNLoss, [K, B]) ->
               loss.backward() (autograd) -> torch.optim step -> new PER priorities |td| ->
               HardUpdate.step (TorchRL's; copies every target_update_interval updates)
    track      returns, accumulated Qtarget, a CSV row per finished episode
    evaluate   every eval.every_frames: each agent's greedy path, scored against the oracle

What is shared and what is not. Agent k has its own Q network, target network, optimiser state
(one ``torch.optim`` over stacked weights is K optimisers: RMSProp, Adam and SGD are
elementwise), replay memory with its PER priorities, ε, rover, episode counters, evaluations and
random stream (seeded with its job's ``seed`` and nothing else). The loss is the sum of the
agents' own losses, so autograd gives each agent its own gradient. At a fixed group shape an
agent's results do not depend on its companions, bit for bit; across group sizes they agree in
distribution (batched kernels may sum in another order; README, "Reproducibility").

Per agent the algorithm is the single-seed loop's (``hopper_rl/train/loop.py``) for one rover,
one frame per batch: the transition stored with PER's default priority, then
``updates_per_batch`` updates on every ``agent.learn_every``-th frame once the memory holds
``max(learning_starts, batch_size)`` transitions (PER's independent draws or, with
``replay.sampling=segments``, Eq. 17's one draw per equal priority segment; β annealed to
``beta_end``), ε stepped per update (or per frame with ``agent.eps_anneal_per=frame``), with
``env.slip`` HopperEnv's slip rule. Its random draws come from its own stream, not the global
generators, so the same seed here and in the single-seed loop are two samples of one process.

The rovers: each job's ``HopperEnv`` supplies its transition and observation tables; the K tables
are concatenated (agent k's cells are offset by the cells before it), so one gather steps every
rover, on the same or on different maps. The environment's TorchRL ``step`` would build a
TensorDict per frame, so its raw tables are used, as the greedy evaluation does.

A warm start (``agent.init=PATH``, per job) loads a run's network and target into that agent.

Not supported yet (a one-line error): Q tables and ``agent=fast``'s extras (learning reward,
duplicate weights, the stopping rule), several rovers per agent, more than one frame per batch.
Checkpoints and resume: SIGINT/SIGTERM stops the group at the end of the current frame; every
job then gets a resumable ``checkpoint.pt`` (``status: interrupted``) holding its agent's slice of
the group's state (networks, optimiser, ε, replay memory with priorities, rover and episode in
progress, random stream, counters, evaluations), and :class:`GroupInterrupted` is raised;
``checkpoint.every_frames`` adds periodic ones (against a hard kill). ``resume=true``
(:func:`job_status`) puts the same group back together (:func:`resume_key`) and continues it to
``collector.total_frames``: the same results as the uninterrupted group, bit for bit (tested),
timings aside. Checkpoints hold tensors and plain containers only.
"""

from __future__ import annotations

import copy
import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from hopper_rl.agents import anneal_beta, discounts, make_actor, make_loss, make_optimizer, make_qnet
from hopper_rl.agents.batched import BatchedPrioritizedSampler
from hopper_rl.agents.group import BatchedUniformSampler, GroupReplayBuffer, StackedQNet, TransitionFields
from hopper_rl.agents.networks import count_height_levels
from hopper_rl.agents.segment_sampler import BatchedSegmentSampler
from hopper_rl.agents.warm_start import warm_start
from hopper_rl.config import CONFIG_DIR, DERIVED_KEYS
from hopper_rl.env import make_env
from hopper_rl.env.rules import NUM_ACTIONS
from hopper_rl.errors import HopperError
from hopper_rl.train.checkpoint import FORMAT, RESTORE_ERRORS, atomic_save, damaged, previous_run, terrain_state
from hopper_rl.train.evaluation import greedy_rollout, oracle_scores
from hopper_rl.train.inputs import Inputs
from hopper_rl.train.interrupt import StopOnSignal
from hopper_rl.train.metrics import Convergence
from hopper_rl.train.sinks import EPISODES_CSV, EVALS_CSV, Sinks, check_csv_rows

__all__ = ["GroupInterrupted", "Job", "group_key", "job_status", "resume_key", "train_group", "train_one",
           "unsupported"]

CHECKPOINT = "checkpoint.pt"
ENGINE = "hopper_rl.engine/1"  # the resume state's format: checkpoints this engine can continue
SUMMARY = "summary.json"
# Keys that may differ between the jobs of one group: each agent has its own seed and its own map.
PER_AGENT_KEYS = ("seed", "terrain")
RANDOM_COLUMNS = 3  # per agent and frame: ε coin, random action, random start cell; then minibatch draws
BLOCK_FRAMES = 256  # random draws are taken from each agent's generator this many frames at a time


@dataclass
class Job:
    """One sweep job: its composed config, run directory, name (Hydra's override_dirname) and inputs."""

    cfg: DictConfig
    run_dir: Path
    run_name: str
    inputs: Inputs
    resume: dict | None = None  # the checkpoint it continues from (job_status), or None: a fresh start


class GroupInterrupted(BaseException):
    """SIGINT/SIGTERM stopped a group; each of its jobs has a resumable checkpoint.

    A ``BaseException`` like ``KeyboardInterrupt``: Hydra's job runner must not swallow it."""

    def __init__(self, signal_name: str, frames: int, total: int) -> None:
        self.signum = int(getattr(signal, signal_name))
        self.exit_code = 128 + self.signum  # the shell's convention: 130 for SIGINT, 143 for SIGTERM
        self.frames, self.total_frames = frames, total
        super().__init__(f"interrupted by {signal_name} at frame {frames} of {total}; resumable checkpoint written")


def group_key(cfg: DictConfig) -> str:
    """Jobs with equal keys can be trained as one group: their configs agree but for the seed, the
    map (with observations that do not depend on the map's size) and the warm start's checkpoint."""
    tree = OmegaConf.to_container(cfg, resolve=True)
    drop = ["seed", "resume"] + ([] if cfg.env.observation in ("onehot", "index") else ["terrain"])
    tree["agent"].pop("init", None)  # each agent may start from its own checkpoint (agent.init)
    return json.dumps({k: v for k, v in tree.items() if k not in drop}, sort_keys=True, default=str)


def unsupported(cfg: DictConfig, agents: int = 1) -> list[str]:
    """The settings of ``cfg`` this engine does not run yet (empty: it runs it), for a group of
    ``agents``."""
    a = cfg.agent
    unsupported = [
        (bool(a.get("table", False)), "agent.table (Q tables)"),
        (bool(a.get("learning_reward")), "agent.learning_reward"),
        (bool(a.get("dedup_weights", False)), "agent.dedup_weights"),
        (int(cfg.eval.stop_when_stable) != 0, "eval.stop_when_stable"),
        (str(cfg.eval.get("stop_rule", "stable")) != "stable", f"eval.stop_rule={cfg.eval.get('stop_rule')}"),
        (cfg.eval.get("max_steps") is not None, f"eval.max_steps={cfg.eval.get('max_steps')}"),
        (int(cfg.env.num_envs) != 1, f"env.num_envs={cfg.env.num_envs} (one rover per agent)"),
        (int(cfg.collector.steps_per_batch) != 1, "collector.steps_per_batch != 1"),
        # K live viewers (spawn) or K servers on one port (serve) are not what a sweep wants
        (agents > 1 and str(cfg.record.mode).lower() not in ("off", "save"),
         f"record.mode={cfg.record.mode} (off or save in a group)"),
    ]
    return [name for flag, name in unsupported if flag] + hand_set_torchrl_nodes(cfg)


def check_supported(cfg: DictConfig, agents: int = 2) -> None:
    """A one-line error naming every setting of ``cfg`` this engine does not run yet."""
    bad = unsupported(cfg, agents)
    if bad:
        raise HopperError(f"hydra/launcher=vectorized does not support {', '.join(bad)}; "
                          f"run these jobs with another launcher")


def train_one(cfg: DictConfig, run_dir: Path, run_name: str, inputs: Inputs) -> dict:
    """One run (``python -m hopper_rl.run``, or a sweep job of another launcher): a group of one.
    Continues the run in ``run_dir`` with ``resume=true`` (:func:`job_status`)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    job = Job(cfg, run_dir, run_name, inputs)
    summary = job_status(job)
    return summary if summary is not None else train_group([job])[0]


def hand_set_torchrl_nodes(cfg: DictConfig) -> list[str]:
    """The replay's TorchRL ConfigStore nodes (``replay.torchrl``, ``replay.samplers``) that differ
    from what ``conf/`` ships. The engine builds its batched replay from the keys those nodes are
    derived from, so a node set by hand would be ignored here: refused instead, by name. (The
    loss, target updater and optimiser are built from ``agent.torchrl``'s nodes themselves.)"""
    replay_file = Path(CONFIG_DIR) / "replay" / f"{cfg.replay.kind}.yaml"
    agent_nodes = OmegaConf.load(Path(CONFIG_DIR) / "agent" / "torchrl" / "dqn.yaml")
    shipped = {"agent": OmegaConf.create({"torchrl": agent_nodes}),  # agent/*.yaml pull it in as agent.torchrl
               "replay": OmegaConf.load(replay_file) if replay_file.is_file() else OmegaConf.create()}
    changed = []
    for key in DERIVED_KEYS:
        if key.startswith("agent."):
            continue
        group, name = key.split(".")
        node, ref = cfg[group].get(name), shipped[group].get(name)
        as_set = None if node is None else OmegaConf.to_container(node, resolve=False)
        if as_set != (None if ref is None else OmegaConf.to_container(ref, resolve=False)):
            changed.append(f"{key} set by hand (this engine reads the keys it is derived from)")
    return changed


def write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def job_status(job: Job) -> dict | None:
    """Read the job's run directory before training. Returns the summary when ``resume=true`` finds
    the job finished (it is then not trained again); otherwise None, with :attr:`Job.resume` set to
    the checkpoint an interrupted or periodically saved run continues from (``resume=true``), or
    left None for a fresh start.

    Refuses, with one line: a fresh start in a directory holding an unfinished run (forgetting
    ``resume=true`` must not overwrite a night's work); a resume whose settings (but
    ``record.*``, ``checkpoint.*``, ``progress``, ``threads``) or map differ from the checkpoint's;
    an unfinished checkpoint this engine did not write."""
    path = job.run_dir / CHECKPOINT
    ckpt = previous_run(job.cfg, path, job.inputs.terrain)
    if ckpt is None:
        return None
    status = ckpt.get("status", "finished")
    if status == "finished":
        print(f"resume: the run in {job.run_dir} has finished; nothing to do", file=sys.stderr)
        summary = ckpt.get("summary")
        if not isinstance(summary, dict):
            raise HopperError(f"{path}: finished checkpoint without a summary")
        if not (job.run_dir / SUMMARY).exists():  # killed between the final checkpoint and the summary
            write_json(job.run_dir / SUMMARY, summary)
        return summary
    state = ckpt.get("resume")
    if not isinstance(state, dict) or state.get("engine") != ENGINE:
        raise HopperError(f"{path}: damaged checkpoint, or an unfinished run of an earlier version of the "
                          f"training code: it cannot be continued (train it again without resume=true)")
    job.resume = ckpt
    return None


def resume_key(job: Job) -> str:
    """Jobs resumed together must continue the group they were trained in (same frame, same
    companions): the group's members and frame, or "" for a fresh start."""
    if job.resume is None:
        return ""
    state = job.resume["resume"]
    return json.dumps({"frames": state["frames"], "members": state["group"]["members"]})


class Rovers:
    """One rover per agent, each on its own job's map: the jobs' transition tables concatenated."""

    def __init__(self, jobs: list[Job]) -> None:
        self.envs = [make_env(j.cfg.env, j.inputs.terrain, seed=int(j.cfg.seed), num_envs=1) for j in jobs]
        dims = {e.observations.shape[1] for e in self.envs}
        if len(dims) != 1:
            raise HopperError(f"a vectorised group needs one observation size, got {sorted(dims)}")
        sizes = torch.tensor([e.terrain.levels.size for e in self.envs])
        self.offset = torch.cumsum(sizes, 0) - sizes
        t = [e.table for e in self.envs]
        off = [int(o) for o in self.offset]
        self.next_state = torch.cat([torch.as_tensor(x.next_state) + o for x, o in zip(t, off, strict=True)])
        self.reward = torch.cat([torch.as_tensor(x.reward, dtype=torch.float32) for x in t])
        self.terminal = torch.cat([torch.as_tensor(x.terminal) for x in t])
        self.goal_hit = torch.cat([torch.as_tensor(x.reached_goal) for x in t])
        self.flat_next, self.flat_reward = self.next_state.reshape(-1), self.reward.reshape(-1)
        self.flat_terminal, self.flat_success = self.terminal.reshape(-1), (self.terminal & self.goal_hit).reshape(-1)
        self.obs = torch.cat([e.observations for e in self.envs])
        self.start = torch.tensor([e.terrain.index(e.terrain.start) for e in self.envs]) + self.offset
        self.random_start = torch.tensor([e.start_mode == "random" for e in self.envs])
        goal = [e.terrain.index(e.terrain.goal) for e in self.envs]
        self.pool_size = sizes - 1  # random starts: any cell but the goal
        self.goal_local = torch.tensor(goal)
        self.max_steps = torch.tensor([e.max_steps for e in self.envs])
        self.slip = torch.tensor([e.slip for e in self.envs], dtype=torch.float64)
        self.slips = bool((self.slip > 0).any())
        width = max(int(s) for s in sizes)  # per-agent observation tables, padded, for evaluations
        self.eval_obs = torch.zeros(len(jobs), width, self.obs.shape[1])
        for k, e in enumerate(self.envs):
            self.eval_obs[k, : e.observations.shape[0]] = e.observations
        self.state = self.start.clone()
        self.steps = torch.zeros(len(jobs), dtype=torch.int64)

    def draw_start(self, uniform: torch.Tensor) -> torch.Tensor:
        """Start cells (global indices) from ``uniform [K]``: fixed, or uniform over all cells but the goal."""
        pick = (uniform * self.pool_size).long().clamp_(max=self.pool_size - 1)
        pick = pick + (pick >= self.goal_local).long()  # skip the goal
        return torch.where(self.random_start, pick + self.offset, self.start)

    def executed(self, action: torch.Tensor, uniform: torch.Tensor) -> torch.Tensor:
        """The actions executed for the chosen ones under ``env.slip`` (HopperEnv.slipped's rule,
        Eq. 3), from ``uniform [K, 2]``: with probability ``slip`` (first column) the move is one of
        the three other actions, uniformly (second column: ``action + 1 + floor(3 u) mod 4``)."""
        slips = uniform[:, 0] < self.slip
        shift = 1 + (uniform[:, 1] * 3).long().clamp_(max=2)
        return torch.where(slips, (action + shift) % 4, action)

    def step(self, action: torch.Tensor, slip_uniform: torch.Tensor | None = None) -> tuple[torch.Tensor, ...]:
        """One step of every rover: ``(next cells, rewards, terminated, reached the goal, done,
        moves)``, ``moves`` the executed moves' rows ``cell * 4 + action`` of the flat tables;
        ``slip_uniform [K, 2]`` (with ``env.slip > 0``) draws the slips."""
        if self.slips:
            action = self.executed(action, slip_uniform)
        at = torch.add(action, self.state, alpha=NUM_ACTIONS)  # one flat index for the [cells * actions] tables
        nxt, reward = self.flat_next.index_select(0, at), self.flat_reward.index_select(0, at)
        term, success = self.flat_terminal.index_select(0, at), self.flat_success.index_select(0, at)
        self.steps += 1
        return nxt, reward, term, success, term | (self.steps >= self.max_steps), at  # done: ended or truncated


class Learners:
    """The K agents' learning state: the stacked Q network inside TorchRL's loss, target updater,
    optimiser and replay buffer (:mod:`hopper_rl.agents.group`), ε and counters."""

    def __init__(self, jobs: list[Job], rovers: Rovers) -> None:
        cfg = jobs[0].cfg
        obs_dim = rovers.obs.shape[1]
        a, r = cfg.agent, cfg.replay
        nets, targets = [], []
        for j in jobs:  # agent k's initial weights: what make_qnet gives under its own seed
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(j.cfg.seed))
                nets.append(make_qnet(j.cfg.agent, obs_dim, j.inputs.terrain.levels.size,
                                      height_levels=count_height_levels(j.inputs.terrain.levels)))
            targets.append(nets[-1])
            if j.cfg.agent.get("init"):  # agent.init=PATH (per job): a run's network and its target
                targets[-1] = copy.deepcopy(nets[-1])
                warm_start(nets[-1], j.cfg.agent.init, j.inputs.terrain, j.cfg.agent, j.cfg.env, target=targets[-1])
        k = len(jobs)
        self.net = StackedQNet(nets, str(a.activation))
        actor = make_actor(self.net, rovers.envs[0].action_spec_unbatched)
        self.loss, self.updater = make_loss(a, actor, self.net)  # GroupDQNLoss + HardUpdate (TorchRL's nodes)
        with torch.no_grad():  # the target starts as the online net, or as the warm start's target
            self.loss.target.flat.copy_(self.net.flat_from([t.state_dict() for t in targets]))
        self.optim = make_optimizer(a, self.loss)
        self.gamma = float(a.gamma)
        self.batch_size = int(a.batch_size)
        self.updates_per_frame = int(a.updates_per_batch)
        self.learning_starts = max(int(a.learning_starts), self.batch_size)
        # cadence and ε schedule as the single-seed loop's (hopper_rl.train.loop.learn)
        self.learn_every = int(a.get("learn_every", 1))
        self.eps_per_frame = str(a.get("eps_anneal_per", "update")) == "frame"
        if r.kind == "prioritized":  # replay.sampling: TorchRL's independent draws, or Eq. 17's segments
            segments = r.get("sampling", "independent") == "segments"
            kind = BatchedSegmentSampler if segments else BatchedPrioritizedSampler
            sampler = kind(k, int(r.size), float(r.alpha), float(r.beta), float(r.eps), clip=r.get("priority_clip"),
                           new_priority=str(r.get("new_priority", "seen")))
        else:
            sampler = BatchedUniformSampler()
        self.fields = TransitionFields(obs_dim)
        self.replay = GroupReplayBuffer(k, int(r.size), self.fields.width, self.batch_size, sampler)
        # every move's replay row (cell * 4 + action, Rovers' flat order), so storing a frame is one
        # look-up and one write instead of a write per field (size: 4 rows per cell, small beside
        # the replay memory's capacity rows)
        # TD target: r + discount * Q_target(s', a*); agent.terminal_mask=false: γ on terminal moves too
        discount = discounts(self.gamma, rovers.flat_terminal, bool(a.get("terminal_mask", True)))
        self.transitions = self.fields.rows(
            rovers.obs.repeat_interleave(NUM_ACTIONS, 0), torch.arange(NUM_ACTIONS).repeat(len(rovers.obs)),
            rovers.flat_reward, rovers.obs[rovers.flat_next], discount)
        self.slips = rovers.slips
        self.eps_init = torch.tensor(float(a.eps_init), dtype=torch.float32)
        self.eps_end = torch.tensor(float(a.eps_end), dtype=torch.float32)
        self.eps_delta = (self.eps_init - self.eps_end) / int(a.eps_anneal_steps)  # as EGreedyModule.step
        self.eps = self.eps_init.expand(k).clone()
        self.updates = 0
        self.loss_sum = torch.zeros(k, dtype=torch.float64)

    def step_eps(self) -> None:
        """EGreedyModule.step's arithmetic: ε down by one step, not below ``eps_end``."""
        self.eps = torch.maximum(self.eps_end, self.eps - self.eps_delta)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, coin: torch.Tensor, random_action: torch.Tensor) -> torch.Tensor:
        """ε-greedy actions ``[K]``: ``random_action`` (long) where ``coin < ε``, else the greedy one."""
        greedy = self.net(obs.unsqueeze(1)).squeeze(1).argmax(-1)
        return torch.where(coin < self.eps, random_action, greedy)

    def store(self, moves: torch.Tensor, action: torch.Tensor) -> tuple[int, torch.Tensor, torch.Tensor]:
        """Store the frame's transitions (``moves``: the executed moves, :meth:`Rovers.step`;
        ``action``: the chosen actions, which differ under ``env.slip``); returns the slot, the
        next observations ``[K, D]`` and the discounts ``[K]`` stored."""
        row = self.transitions.index_select(0, moves)
        if self.slips:  # the agent learns from the action it chose, the move from the one executed
            row[:, self.fields.action_column] = action
        return self.replay.add(row), row[:, self.fields.next_obs_columns], row[:, -1]

    def td_target(self, reward: torch.Tensor, next_obs: torch.Tensor, discount: torch.Tensor) -> torch.Tensor:
        """``r + γ (1 - terminated) Q_target(s', a*)`` under the current networks (the loss's);
        ``next_obs [K, n, D]``, the rest ``[K, n]``."""
        return self.loss.td_target(reward, next_obs, discount)

    def learn(self, uniform: torch.Tensor, new_slot: int | None) -> torch.Tensor | None:
        """One update of every agent from its own minibatch (``uniform [K, B]``); with ``new_slot``,
        the replay slot of the frame just collected, also returns that frame's TD target under the
        pre-update networks (the accumulated Qtarget), from the same pass as the minibatch's."""
        index, rows, weight = self.replay.sample_from(uniform, new_slot)
        f = self.fields.view(rows)
        b = self.batch_size
        loss, per_agent, y, td = self.loss.terms(f["obs"], f["action"][:, :b], f["reward"], f["next_obs"],
                                                 f["discount"], weight, rides=rows.shape[1] - b)
        self.optim.zero_grad()
        loss.backward()
        self.optim.step()
        if self.replay.prioritized:
            self.replay.update_priority(index, td.abs())
        self.updater.step()  # TorchRL's HardUpdate: copies on every target_update_interval-th call
        self.updates += 1
        if not self.eps_per_frame:  # EGreedyModule.step per update; eps_anneal_per=frame: per frame (the loop)
            self.step_eps()
        self.loss_sum += per_agent.double()
        return None if new_slot is None else y[:, b]

    def optimizer_state_of(self, k: int) -> dict:
        """Agent k's slice of the optimiser state, in ``torch.optim``'s format for its own network
        (parameters in ``state_dict`` order)."""
        state = self.optim.state_dict()
        flat_state = state["state"].get(0, {})
        shape = self.net.flat.shape
        sliced = {name: self.net.state_dict_of(k, t) for name, t in flat_state.items()
                  if isinstance(t, torch.Tensor) and t.shape == shape}
        keys = list(self.net.state_dict_of(k))
        per_param = {i: {**{n: v.clone() for n, v in flat_state.items() if n not in sliced},
                         **{n: sliced[n][key] for n in sliced}} for i, key in enumerate(keys)}
        return {"state": per_param, "param_groups": [{**g, "params": list(range(len(keys)))}
                                                     for g in state["param_groups"]]}

    # -- one agent's slice of the learning state, for its checkpoint -------------------------------
    def state_of(self, k: int) -> dict:
        """Agent k's learning state beyond its networks, optimiser state and ε (which the checkpoint
        holds at its top level, :meth:`_GroupRun.checkpoint`), as tensors and plain containers
        (``torch.load(weights_only=True)``)."""
        replay, sampler = self.replay, self.replay.sampler
        return {"updates": self.updates, "target_counter": int(self.updater.counter),
                "loss_sum": float(self.loss_sum[k]),
                "replay": {"data": replay.storage.data[k, : len(replay)].clone(), "size": len(replay),
                           "cursor": replay.cursor, "sampler": sampler_state_of(sampler, k)}}

    def load_states(self, ckpts: list[dict]) -> None:
        """Put the K agents back where their checkpoints left them: networks, optimiser state and ε
        from the checkpoint's top level, the rest from :meth:`state_of`'s part of its resume state."""
        with torch.no_grad():
            self.net.flat.copy_(self.net.flat_from([c["qnet"] for c in ckpts]))
            self.loss.target.flat.copy_(self.net.flat_from([c["target"] for c in ckpts]))
        self.load_optimizer_states([c["optimizer"] for c in ckpts])
        self.eps = torch.tensor([c["epsilon"] for c in ckpts], dtype=torch.float32)
        states = [c["resume"]["learner"] for c in ckpts]
        self.updates = int(states[0]["updates"])
        self.updater.counter = int(states[0]["target_counter"])
        self.loss_sum = torch.tensor([s["loss_sum"] for s in states], dtype=torch.float64)
        size = int(states[0]["replay"]["size"])
        self.replay.load_state_dict({
            "storage": {"data": torch.stack([s["replay"]["data"] for s in states]), "size": size},
            "sampler": stack_sampler_states(self.replay.sampler, [s["replay"]["sampler"] for s in states]),
            "cursor": int(states[0]["replay"]["cursor"])})

    def load_optimizer_states(self, states: list[dict]) -> None:
        """The inverse of :meth:`optimizer_state_of` over the K agents."""
        first = states[0]["state"].get(0)
        if not first:  # no step taken yet: nothing to restore
            return
        keys = list(self.net.state_dict_of(0))
        flat_state = {}
        for name, value in first.items():
            if isinstance(value, torch.Tensor) and value.dim() > 0:  # laid out like the parameters: per agent
                flat_state[name] = self.net.flat_from([{key: s["state"][i][name] for i, key in enumerate(keys)}
                                                       for s in states])
            else:  # e.g. the step count, the same for every agent
                flat_state[name] = value
        self.optim.load_state_dict({"state": {0: flat_state}, "param_groups": self.optim.state_dict()["param_groups"]})


def sampler_state_of(sampler: Any, k: int) -> dict:
    """Agent k's rows of a batched sampler's state (nothing for uniform sampling)."""
    return {name: value[k].clone() for name, value in sampler.state_dict().items()}


def stack_sampler_states(sampler: Any, states: list[dict]) -> dict:
    return {name: torch.stack([s[name] for s in states]) for name in sampler.state_dict()}


@dataclass
class AgentLog:
    """One agent's outputs (the per-job output layer, :class:`hopper_rl.train.sinks.Sinks`: CSV logs
    and recording) and its episode counters and evaluations."""

    job: Job
    sinks: Sinks
    episodes: int = 0
    first_success: dict | None = None
    convergence: Convergence = field(default_factory=Convergence)
    greedy: Any = None
    values: torch.Tensor | None = None
    resumes: int = 0

    def close(self) -> None:
        self.sinks.close()


def _open_logs(jobs: list[Job]) -> list[AgentLog]:
    logs: list[AgentLog] = []
    try:
        for j in jobs:
            state = None if j.resume is None else j.resume["resume"]
            if state is None:
                for stale in [j.run_dir / SUMMARY, j.run_dir / CHECKPOINT, *j.run_dir.glob("*.resume*.rrd")]:
                    stale.unlink(missing_ok=True)  # a fresh start: earlier results must not sit beside it
                rows, resumes = None, 0
            else:
                rows = {EPISODES_CSV: int(state["csv_rows"]["episodes"]), EVALS_CSV: int(state["csv_rows"]["evals"])}
                check_csv_rows(j.run_dir, rows)
                resumes = int(state["resumes"]) + 1
            sinks = Sinks(j.cfg, j.run_dir, j.run_name, j.inputs.terrain, j.inputs.plan.min_energy.path, resumes, rows)
            logs.append(AgentLog(j, sinks, resumes=resumes))
    except BaseException:
        for log in logs:
            log.close()
        raise
    return logs


def train_group(jobs: list[Job]) -> list[dict]:
    """Train the jobs' agents together; write every job's outputs; return their summaries (in order).

    Jobs with :attr:`Job.resume` set (:func:`job_status`) continue from their checkpoints, which
    must come from one group at one frame. Raises :class:`HopperError` on a setting the engine does
    not run, :class:`GroupInterrupted` after SIGINT/SIGTERM (every job then has a resumable
    checkpoint)."""
    if not jobs:
        return []
    for j in jobs:
        check_supported(j.cfg, len(jobs))
    keys = {group_key(j.cfg) for j in jobs}
    if len(keys) != 1:
        raise HopperError("a vectorised group's jobs must differ only in seed and terrain")
    if len({resume_key(j) for j in jobs}) != 1:
        raise HopperError("the jobs of a group must all start fresh or all continue one group's checkpoints")
    for j in jobs:
        j.run_dir.mkdir(parents=True, exist_ok=True)
    rovers = Rovers(jobs)
    learners = Learners(jobs, rovers)
    states = None if jobs[0].resume is None else [j.resume["resume"] for j in jobs]
    if states is not None:
        try:
            learners.load_states([j.resume for j in jobs])
        except RESTORE_ERRORS as exc:
            raise damaged(jobs[0].run_dir / CHECKPOINT, exc) from None
    logs = _open_logs(jobs)
    try:
        with StopOnSignal() as stop:
            run = _GroupRun(jobs, rovers, learners, logs, stop)
            if states is not None:
                run.load_states(states)
            run.loop()
            stop.saving = True  # from here on a signal no longer stops anything: finishing is quicker
            if stop.requested and run.frames < run.total:
                run.checkpoint("interrupted")
                raise GroupInterrupted(str(stop.signal_name), run.frames, run.total)
            summaries = run.finish()
            for k, s in enumerate(summaries):
                run.checkpoint("finished", k, s)
                write_json(jobs[k].run_dir / SUMMARY, s)
    finally:
        for log in logs:
            log.close()
    return summaries


class _GroupRun:
    """The lockstep loop over frames: act -> step -> store -> learn -> track -> evaluate."""

    def __init__(self, jobs: list[Job], rovers: Rovers, learners: Learners, logs: list[AgentLog],
                 stop: StopOnSignal) -> None:
        self.jobs, self.rovers, self.learners, self.logs, self.stop = jobs, rovers, learners, logs, stop
        cfg = jobs[0].cfg
        self.cfg, self.k = cfg, len(jobs)
        self.total = int(cfg.collector.total_frames)
        self.eval_every = int(cfg.eval.every_frames)
        self.ckpt_every = int(cfg.checkpoint.every_frames)
        self.frames = 0
        # the β schedule's settings read once: an OmegaConf attribute read per frame costs more than the
        # schedule itself
        self.beta_schedule = SimpleNamespace(**{key: cfg.replay.get(key) for key in
                                                ("beta", "beta_end", "beta_anneal_frames", "beta_increment")})
        self.generators = [torch.Generator().manual_seed(int(j.cfg.seed)) for j in jobs]
        self.columns = RANDOM_COLUMNS + learners.batch_size * learners.updates_per_frame
        # env.slip's two draws per frame come last, so runs without slip keep their draws (and results)
        self.slip_column = self.columns
        self.columns += 2 * rovers.slips
        self.block: torch.Tensor | None = None
        self.block_actions: torch.Tensor | None = None
        self.ret = torch.zeros(self.k)
        self.qtarget = torch.zeros(self.k)
        self.loss_mark = torch.zeros(self.k, dtype=torch.float64)
        self.count_mark = torch.zeros(self.k, dtype=torch.int64)
        self.recording = any(str(j.cfg.record.mode).lower() != "off" for j in jobs)
        # each rover's cells in its current episode (local indices), for recorded trajectories:
        # one indexed write per frame instead of K Python appends
        self.agents = torch.arange(self.k)
        self.history = torch.zeros(int(rovers.max_steps.max()) + 1, self.k, dtype=torch.int64)
        self.history[0] = rovers.state - rovers.offset
        self.t0 = time.perf_counter()
        self.wall = 0.0

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    # -- checkpoints --------------------------------------------------------------------------------
    def agent_state(self, k: int) -> dict:
        """What agent k's resume needs beyond its networks: its slice of every piece of run state,
        as tensors and plain containers (a checkpoint is data: ``torch.load(weights_only=True)``)."""
        rv, log = self.rovers, self.logs[k]
        mid_block = self.frames % BLOCK_FRAMES != 0 and self.block is not None
        return {
            "engine": ENGINE, "frames": self.frames, "resumes": log.resumes, "elapsed": self.elapsed(),
            "group": {"size": self.k, "index": k, "members": [str(j.run_dir) for j in self.jobs]},
            "learner": self.learners.state_of(k),
            "rover": {"cell": int(rv.state[k] - rv.offset[k]), "steps": int(rv.steps[k])},
            "episode": {"return": float(self.ret[k]), "qtarget": float(self.qtarget[k]),
                        "loss_mark": float(self.loss_mark[k]), "count_mark": int(self.count_mark[k]),
                        "history": self.history[:, k].clone()},
            # the agent's random stream: its generator, and the block of draws in use (if any)
            "rng": self.generators[k].get_state(), "block": self.block[:, k].clone() if mid_block else None,
            "log": {"episodes": log.episodes, "first_success": log.first_success, "evals": log.convergence.evals,
                    "values": log.values},
            "csv_rows": {"episodes": log.episodes, "evals": len(log.convergence.evals)},
        }

    def load_states(self, states: list[dict]) -> None:
        """Put the run back where the agents' checkpoints (:meth:`agent_state`) left it; the learners
        were restored before (:meth:`Learners.load_states`)."""
        rv = self.rovers
        try:
            self.frames = int(states[0]["frames"])
            rv.state = torch.tensor([s["rover"]["cell"] for s in states]) + rv.offset
            rv.steps = torch.tensor([s["rover"]["steps"] for s in states])
            self.ret = torch.tensor([s["episode"]["return"] for s in states], dtype=torch.float32)
            self.qtarget = torch.tensor([s["episode"]["qtarget"] for s in states], dtype=torch.float32)
            self.loss_mark = torch.tensor([s["episode"]["loss_mark"] for s in states], dtype=torch.float64)
            self.count_mark = torch.tensor([s["episode"]["count_mark"] for s in states], dtype=torch.int64)
            self.history = torch.stack([s["episode"]["history"] for s in states], 1)
            for g, s in zip(self.generators, states, strict=True):
                g.set_state(s["rng"])
            if self.frames % BLOCK_FRAMES:
                self.block = torch.stack([s["block"] for s in states], 1)
                self.block_actions = (self.block[..., 1] * NUM_ACTIONS).long().clamp_(max=NUM_ACTIONS - 1)
            for log, s in zip(self.logs, states, strict=True):
                log.episodes, log.first_success = int(s["log"]["episodes"]), s["log"]["first_success"]
                log.convergence.evals = list(s["log"]["evals"])
                log.values = s["log"]["values"]
            self.t0 = time.perf_counter() - float(states[0]["elapsed"])  # seconds columns continue
        except RESTORE_ERRORS as exc:
            raise damaged(self.jobs[0].run_dir / CHECKPOINT, exc) from None

    def checkpoint(self, status: str, k: int | None = None, summary: dict | None = None) -> None:
        """Every agent's (or agent k's) ``checkpoint.pt``, atomically: ``periodic`` and
        ``interrupted`` ones hold what a resume restores; a ``finished`` one the summary."""
        for i in range(self.k) if k is None else [k]:
            job, learner = self.jobs[i], self.learners
            atomic_save({
                "format": FORMAT, "config": OmegaConf.to_container(job.cfg, resolve=True),
                "qnet": learner.net.state_dict_of(i), "target": learner.net.state_dict_of(i, learner.loss.target.flat),
                "optimizer": learner.optimizer_state_of(i), "epsilon": float(learner.eps[i]),
                "frames": self.frames, "episodes": self.logs[i].episodes, "obs_dim": int(self.rovers.obs.shape[1]),
                "terrain": terrain_state(job.inputs.terrain), "status": status, "signal": self.stop.signal_name,
                "summary": summary, "resume": None if status == "finished" else self.agent_state(i),
            }, job.run_dir / CHECKPOINT)

    def draws(self) -> tuple[torch.Tensor, torch.Tensor]:
        """This frame's uniform draws ``[K, columns]``, each row from its own agent's generator, and
        the random actions ``[K]`` its second column gives (converted a block at a time)."""
        t = self.frames % BLOCK_FRAMES
        if t == 0:
            self.block = torch.stack([torch.rand(BLOCK_FRAMES, self.columns, generator=g) for g in self.generators], 1)
            self.block_actions = (self.block[..., 1] * NUM_ACTIONS).long().clamp_(max=NUM_ACTIONS - 1)
        return self.block[t], self.block_actions[t]

    def loop(self) -> None:
        rv, ln = self.rovers, self.learners
        bar = tqdm(total=self.total * self.k, initial=self.frames * self.k, unit="frame", disable=not self.cfg.progress,
                   dynamic_ncols=True, mininterval=0.5 if sys.stderr.isatty() else 10.0)
        obs = rv.obs.index_select(0, rv.state)
        while self.frames < self.total and not self.stop.requested:
            u, random_action = self.draws()
            action = ln.act(obs, u[:, 0], random_action)
            nxt, reward, _, success, done, moves = rv.step(action, u[:, self.slip_column:])
            slot, next_obs, discount = ln.store(moves, action)
            self.frames += 1
            y = None
            learning = len(ln.replay) >= ln.learning_starts
            if learning and ln.updates_per_frame and self.frames % ln.learn_every == 0:
                b = ln.batch_size
                for i in range(ln.updates_per_frame):
                    if ln.replay.prioritized:  # per minibatch: replay.beta_increment counts them
                        anneal_beta(ln.replay, self.beta_schedule, self.frames, self.total, samples=ln.updates + 1)
                    out = ln.learn(u[:, RANDOM_COLUMNS + i * b: RANDOM_COLUMNS + (i + 1) * b], slot if i == 0 else None)
                    y = out if i == 0 else y
            if learning and ln.eps_per_frame:  # agent.eps_anneal_per=frame: ε stepped once per frame
                ln.step_eps()
            if y is None:
                y = ln.td_target(reward[:, None], next_obs.unsqueeze(1), discount[:, None])
                y = y.squeeze(1)
            if self.track(reward, y, nxt, success, done):  # an episode ended: new start cells there
                rv.state = torch.where(done, rv.draw_start(u[:, 2]), nxt)
                rv.steps = torch.where(done, 0, rv.steps)
                obs = rv.obs.index_select(0, rv.state)
                if self.recording:
                    self.history[0] = torch.where(done, rv.state - rv.offset, self.history[0])
            else:  # the next observation is the next frame's observation
                rv.state, obs = nxt, next_obs
            if self.frames % self.eval_every == 0:
                self.evaluate()
            if self.frames % 1000 == 0:
                bar.update(1000 * self.k)
            if self.ckpt_every and self.frames % self.ckpt_every == 0 and self.frames < self.total:
                self.checkpoint("periodic")
        self.wall = time.perf_counter() - self.t0
        bar.close()

    def track(self, reward: torch.Tensor, y: torch.Tensor, nxt: torch.Tensor, success: torch.Tensor,
              done: torch.Tensor) -> bool:
        """Running returns and accumulated Qtargets; a row per finished episode (as EpisodeTracker).
        Whether any episode ended."""
        self.ret += reward
        self.qtarget += y
        if self.recording:
            self.history[self.rovers.steps, self.agents] = nxt - self.rovers.offset
        if not bool(done.any()):
            return False
        ln, seconds = self.learners, round(time.perf_counter() - self.t0, 3)
        for k in done.nonzero().flatten().tolist():
            log = self.logs[k]
            count = ln.updates - int(self.count_mark[k])
            loss = float(ln.loss_sum[k] - self.loss_mark[k]) / count if count else math.nan
            log.episodes += 1
            row = {"episode": log.episodes, "frames": self.frames, "seconds": seconds,
                   "steps": int(self.rovers.steps[k]), "return": float(self.ret[k]), "success": int(success[k]),
                   "epsilon": float(ln.eps[k]), "loss": float(loss), "qtarget": float(self.qtarget[k])}
            if row["success"] and log.first_success is None:
                log.first_success = {"frames": self.frames, "episode": log.episodes, "seconds": seconds}
            if self.recording:
                cells = self.history[: row["steps"] + 1, k].tolist()
                row["_trajectory"] = [log.job.inputs.terrain.cell(c) for c in cells]
            log.sinks.episodes([row])
        self.ret[done] = 0.0
        self.qtarget[done] = 0.0
        self.loss_mark[done] = ln.loss_sum[done]
        self.count_mark[done] = ln.updates
        return True

    @torch.no_grad()
    def evaluate(self) -> None:
        """Every agent's greedy path from one forward pass over all agents' observation tables."""
        q_all = self.learners.net(self.rovers.eval_obs)
        seconds = round(time.perf_counter() - self.t0, 3)
        for k, log in enumerate(self.logs):
            env, plan = self.rovers.envs[k], log.job.inputs.plan
            q = q_all[k, : env.observations.shape[0]]
            greedy = greedy_rollout(q, env, self.learners.gamma)
            new_values = q.max(-1).values
            start = env.terrain.index(env.terrain.start)
            change = math.inf if log.values is None else float((new_values[start] - log.values[start]).abs())
            log.greedy, log.values = greedy, new_values
            gap = None if greedy.energy is None else round(greedy.energy - plan.min_energy.energy, 9)
            row = {"episode": log.episodes, "frames": self.frames, "seconds": seconds,
                   "reached": int(greedy.reached), "energy": greedy.energy, "steps": greedy.steps,
                   "discounted_return": greedy.discounted_return, "energy_gap": gap,
                   "value_change": change, "path": json.dumps([list(c) for c in greedy.path])}
            log.convergence.add({**row, "path": greedy.path, "reached": greedy.reached})
            log.sinks.evaluation(row, greedy.path, greedy.reached)

    def finish(self) -> list[dict]:
        if not self.logs[0].convergence.evals or self.logs[0].convergence.evals[-1]["frames"] != self.frames:
            self.evaluate()
        wall = max(self.wall, 1e-9)
        out = []
        for log in self.logs:
            j, plan, greedy = log.job, log.job.inputs.plan, log.greedy
            out.append({
                "run_name": j.run_name, "terrain": j.inputs.terrain.name, "agent": str(j.cfg.agent.name),
                "replay": str(j.cfg.replay.kind), "seed": int(j.cfg.seed),
                "frames": self.frames, "episodes": log.episodes, "updates": self.learners.updates,
                "wall_seconds": round(wall, 3), "frames_per_second": round(self.frames / wall, 1),
                "stopped_early": False, "first_success": log.first_success,
                "converged_episode": log.convergence.converged_episode(),
                **oracle_scores(greedy, plan),
                "resumes": log.resumes, "stop_rule": "stable", "fixed_point": None,  # the loop's keys
                # the group: wall_seconds and frames_per_second above are the group's, per agent
                "vectorized": {"agents": self.k, "aggregate_frames_per_second": round(self.k * self.frames / wall, 1)},
            })
        return out
