"""The one training engine: K independent agents of the DQN family trained in lockstep, K >= 1.

Every entry point trains here. ``python -m hopper_rl.run +exp=...`` is a group of one
(:func:`train`); ``python -m hopper_rl.run -m ... seed='range(16)' hydra/launcher=vectorized``
hands the sweep's jobs to :func:`train_group` (through the launcher plugin in ``hydra_plugins/``)
as groups of K agents; ``agent=tabular`` is the same engine with Q tables. Each job keeps its own run
directory (``summary.json``, ``episodes.csv``, ``evals.csv``, ``checkpoint.pt``, ``recording.rrd``).

A step, once for all K agents and their N = ``env.num_envs`` rovers each (:meth:`_GroupRun.loop`):

    draws      each agent's uniforms from its own torch.Generator (a block of steps at a time)
    act        ε-greedy on the stacked Q network or tables (hopper_rl.agents.group)
    step       every rover through its job's HopperEnv transition table (Rovers): N frames per agent
    store      GroupReplayBuffer.add: one looked-up transition row per rover (TorchRL ReplayBuffer),
               with the reward the agent learns from (agent.learning_reward, else the env's)
    learn      every collector.steps_per_batch steps (a batch): agent.updates_per_batch times
               GroupReplayBuffer.sample_from -> (duplicate weights) -> GroupDQNLoss.terms (TorchRL
               DQNLoss, [K, B]) -> loss.backward() (autograd) -> torch.optim step -> new PER
               priorities |td| -> HardUpdate.step (TorchRL's; copies every target_update_interval;
               agent.target_tau: SoftUpdate's Polyak step instead)
    track      returns, accumulated Qtarget, a CSV row per finished episode
    evaluate   every eval.every_frames: each agent's greedy path, scored against the oracle; then
               each agent's stopping rule (eval.stop_rule: stable, or fixed_point, stopping.py)

What is shared and what is not. Agent k has its own Q network (or table), target, optimiser state
(one ``torch.optim`` over stacked weights is K optimisers: RMSProp, Adam and SGD are
elementwise), replay memory with its PER priorities, ε, rovers, episode counters, evaluations,
stopping rule and random stream (seeded with its job's ``seed`` and nothing else). The loss is the
sum of the agents' own losses, so autograd gives each agent its own gradient. At a fixed group
shape an agent's results do not depend on its companions, bit for bit; across group sizes they
agree in distribution (batched kernels may sum in another order; README, "Reproducibility").

Per agent: each transition stored with PER's default priority; ``updates_per_batch`` updates per
batch that reaches a multiple of ``agent.learn_every`` frames, once the memory holds
``max(learning_starts, batch_size)`` transitions (PER's independent draws or, with
``replay.sampling=segments``, Eq. 17's one draw per equal priority segment; β annealed to
``beta_end``); ε stepped per update (or per frame with ``agent.eps_anneal_per=frame``);
``env.slip`` HopperEnv's slip rule. An agent whose stopping rule fires writes its outputs then and
is no longer logged; the group trains on until every agent has stopped or the frames are done.

The rovers: each job's ``HopperEnv`` supplies its transition and observation tables; the K tables
are concatenated (agent k's cells are offset by the cells before it), so one gather steps every
rover, on the same or on different maps. Why not the environment's TorchRL ``step`` and a TorchRL
collector: they build TensorDicts per step, several times a frame's whole cost at K = 1 (the
single-seed TorchRL loop that did so ran the paper's agent at 0.45x SB3; deleted, last at commit
7dc2103; ``benchmarks/results/pipeline_overhead.md``), so the tables are used as the greedy
evaluation uses them, and ``tests/test_vectorized.py`` checks every stored transition against
``HopperEnv.step``.

A warm start (``agent.init=PATH``, per job) loads a run's network and target into that agent.
Not supported (a one-line error): TorchRL replay nodes set by hand, live recording modes in groups.

Checkpoints and resume: SIGINT/SIGTERM stops the group at the end of the current batch; every
running job then gets a resumable ``checkpoint.pt`` (``status: interrupted``) holding its agent's
slice of the group's state (networks, optimiser, ε, replay memory with priorities, rovers and
episodes in progress, tried moves, random stream, counters, evaluations), and
:class:`TrainingInterrupted` is raised; ``checkpoint.every_frames`` adds periodic ones (against a
hard kill). ``resume=true`` (:func:`job_status`) puts the same group back together
(:func:`resume_key`) and continues it to ``collector.total_frames``: the same results as the
uninterrupted group, bit for bit (tested), timings aside. (An agent that had stopped by its rule
is finished and not trained again; the rest then continue as a smaller group: equal in
distribution.) Checkpoints hold tensors and plain containers only.
"""

from __future__ import annotations

import copy
import json
import math
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from hopper_rl.agents import anneal_beta, discounts, make_actor, make_loss, make_optimizer, make_qnet
from hopper_rl.agents.batched import BatchedPrioritizedSampler
from hopper_rl.agents.group import BatchedUniformSampler, GroupReplayBuffer, TransitionFields, stack_qnets
from hopper_rl.agents.learning import duplicate_weights, learning_reward_table
from hopper_rl.agents.networks import count_height_levels
from hopper_rl.agents.segment_sampler import BatchedSegmentSampler
from hopper_rl.agents.warm_start import warm_start
from hopper_rl.config import CONFIG_DIR, DERIVED_KEYS
from hopper_rl.env import make_env
from hopper_rl.env.rules import NUM_ACTIONS
from hopper_rl.errors import HopperError
from hopper_rl.jsonfile import write_json
from hopper_rl.train.checkpoint import FORMAT, RESTORE_ERRORS, atomic_save, damaged, previous_run, terrain_state
from hopper_rl.train.evaluation import greedy_rollout, oracle_scores
from hopper_rl.train.inputs import Inputs, prepare
from hopper_rl.train.interrupt import StopOnSignal
from hopper_rl.train.metrics import Convergence
from hopper_rl.train.sinks import EPISODES_CSV, EVALS_CSV, Sinks, check_csv_rows
from hopper_rl.train.stopping import FixedPointCheck, TransitionModel, untried_bound

__all__ = ["TrainingInterrupted", "Job", "group_key", "job_status", "resume_key", "train", "train_group",
           "unsupported"]

CHECKPOINT = "checkpoint.pt"
ENGINE = "hopper_rl.engine/2"  # the resume state's format: checkpoints this engine can continue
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


class TrainingInterrupted(BaseException):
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
    unsupported = [
        # K live viewers (spawn) or K servers on one port (serve) are not what a sweep wants
        (agents > 1 and str(cfg.record.mode).lower() not in ("off", "save"),
         f"record.mode={cfg.record.mode} (off or save in a group)"),
    ]
    return [name for flag, name in unsupported if flag] + hand_set_torchrl_nodes(cfg)


def check_supported(cfg: DictConfig, agents: int = 2) -> None:
    """A one-line error naming every setting of ``cfg`` this engine does not run yet."""
    bad = unsupported(cfg, agents)
    if bad:
        where = "the training engine" if agents == 1 else "hydra/launcher=vectorized"
        raise HopperError(f"{where} does not support {', '.join(bad)}"
                          + ("" if agents == 1 else "; run these jobs with another launcher"))


def train(cfg: DictConfig, run_dir: Path, run_name: str = "run", inputs: Inputs | None = None) -> dict:
    """One run (``python -m hopper_rl.run``, or a sweep job of another launcher): a group of one.
    Writes ``episodes.csv``, ``evals.csv``, ``checkpoint.pt``, ``summary.json`` (and the recording)
    into ``run_dir``; returns the summary. ``inputs``: :func:`hopper_rl.train.inputs.prepare`'s
    result if the caller checked them already. Continues the run in ``run_dir`` with
    ``resume=true`` (:func:`job_status`); raises :class:`TrainingInterrupted` after SIGINT/SIGTERM."""
    inputs = inputs or prepare(cfg)
    check_supported(cfg, agents=1)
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


def uniform_actions(uniform: torch.Tensor) -> torch.Tensor:
    """Uniform draws in [0, 1) -> actions, each of the 4 with probability 1/4."""
    return (uniform * NUM_ACTIONS).long().clamp_(max=NUM_ACTIONS - 1)


def uniform_among(mask: torch.Tensor, uniform: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For draws ``uniform [..., D]`` in [0, 1): indices uniform over the True entries of the last
    dimension of ``mask [..., M]`` (one per draw; 0 where a row has none), and each row's count of
    True entries ``[..., 1]``."""
    cum = mask.cumsum(-1)
    count = cum[..., -1:]
    nth = (uniform * count).long().clamp_(max=(count - 1).clamp(min=0)) + 1  # the nth True entry, from 1
    return torch.searchsorted(cum, nth).clamp_(max=mask.shape[-1] - 1), count


def aimed_actions(untried: torch.Tensor, uniform: torch.Tensor, uniform_action: torch.Tensor) -> torch.Tensor:
    """Random moves aimed at untried ones (``agent.explore=untried``): from the same draw ``uniform
    [K, N]`` that gave ``uniform_action``, an action uniform over the rover's untried actions
    (``untried [K, N, 4]``) where it has any, else ``uniform_action``. Count-based exploration in its
    simplest form: with uniform moves an exploring-starts agent spends most of its frames waiting
    for the last few untried moves of rarely visited cells (benchmarks/results/fast_engine.md)."""
    chosen, count = uniform_among(untried, uniform.unsqueeze(-1))
    return torch.where(count[..., 0] > 0, chosen[..., 0], uniform_action)


class Rovers:
    """``env.num_envs`` rovers (N) per agent, each agent's on its own job's map: the jobs' transition
    tables concatenated (agent k's cells offset by the cells before it), so one gather steps every
    rover. Cells, step counts: ``[K, N]``, global indices."""

    def __init__(self, jobs: list[Job]) -> None:
        self.envs = [make_env(j.cfg.env, j.inputs.terrain, seed=int(j.cfg.seed), num_envs=1) for j in jobs]
        self.n = int(jobs[0].cfg.env.num_envs)  # equal in a group (group_key)
        dims = {e.observations.shape[1] for e in self.envs}
        if len(dims) != 1:
            raise HopperError(f"a vectorised group needs one observation size, got {sorted(dims)}")
        self.sizes = sizes = torch.tensor([e.terrain.levels.size for e in self.envs])  # cells per agent's map
        self.offset = torch.cumsum(sizes, 0) - sizes
        t = [e.table for e in self.envs]
        off = [int(o) for o in self.offset]
        self.next_state = torch.cat([torch.as_tensor(x.next_state) + o for x, o in zip(t, off, strict=True)])
        self.reward = torch.cat([torch.as_tensor(x.reward, dtype=torch.float32) for x in t])
        # what the agents learn from: agent.learning_reward's table, or the environment's reward
        learning = [learning_reward_table(e, j.cfg.agent) for e, j in zip(self.envs, jobs, strict=True)]
        self.learning_reward = self.reward if learning[0] is None else torch.cat(learning)
        self.terminal = torch.cat([torch.as_tensor(x.terminal) for x in t])
        self.goal_hit = torch.cat([torch.as_tensor(x.reached_goal) for x in t])
        self.flat_next, self.flat_reward = self.next_state.reshape(-1), self.reward.reshape(-1)
        self.flat_learning_reward = self.learning_reward.reshape(-1)
        self.flat_terminal, self.flat_success = self.terminal.reshape(-1), (self.terminal & self.goal_hit).reshape(-1)
        self.obs = torch.cat([e.observations for e in self.envs])
        self.start = (torch.tensor([e.terrain.index(e.terrain.start) for e in self.envs]) + self.offset)[:, None]
        self.random_start = torch.tensor([e.start_mode == "random" for e in self.envs])[:, None]
        goal = [e.terrain.index(e.terrain.goal) for e in self.envs]
        self.pool_size = (sizes - 1)[:, None]  # random starts: any cell but the goal
        self.goal_local = torch.tensor(goal)[:, None]
        # each agent's cells as global indices, padded to the largest map ([K, rows]), and which of
        # them a random start may pick (agent.explore=untried's starts)
        local = torch.arange(int(sizes.max()))[None, :]
        self.cells_padded = (local + self.offset[:, None]).clamp(max=int(sizes.sum()) - 1)
        self.start_pool = (local < sizes[:, None]) & (local != self.goal_local)
        self.max_steps = torch.tensor([e.max_steps for e in self.envs])[:, None]
        self.slip = torch.tensor([e.slip for e in self.envs], dtype=torch.float64)[:, None]
        self.slips = bool((self.slip > 0).any())
        width = max(int(s) for s in sizes)  # per-agent observation tables, padded, for evaluations
        self.eval_obs = torch.zeros(len(jobs), width, self.obs.shape[1])
        for k, e in enumerate(self.envs):
            self.eval_obs[k, : e.observations.shape[0]] = e.observations
        self.state = self.start.expand(len(jobs), self.n).clone()
        self.steps = torch.zeros(len(jobs), self.n, dtype=torch.int64)

    def observe(self, cells: torch.Tensor) -> torch.Tensor:
        """The observations ``[K, N, D]`` of cells ``[K, N]``."""
        return self.obs.index_select(0, cells.reshape(-1)).view(*cells.shape, self.obs.shape[1])

    def draw_start(self, uniform: torch.Tensor, wanted: torch.Tensor | None = None) -> torch.Tensor:
        """Start cells (global indices) from ``uniform [K, N]``: fixed, or uniform over all cells but
        the goal; with ``wanted`` ([all cells] bool), uniform over the wanted ones where an agent has any."""
        pick = (uniform * self.pool_size).long().clamp_(max=self.pool_size - 1)
        pick = pick + (pick >= self.goal_local).long()  # skip the goal
        start = torch.where(self.random_start, pick + self.offset[:, None], self.start)
        if wanted is None:
            return start
        nth, count = uniform_among(wanted[self.cells_padded] & self.start_pool, uniform)  # [K, N], [K, 1]
        return torch.where(self.random_start & (count > 0), self.cells_padded.gather(1, nth), start)

    def restart(self, nxt: torch.Tensor, done: torch.Tensor, uniform: torch.Tensor,
                wanted: torch.Tensor | None = None) -> None:
        """After a step: the rovers whose episode ended (``done``) at new start cells (drawn from
        ``uniform [K, N]``, among ``wanted`` cells: :meth:`draw_start`) with their step counts at 0,
        the others at ``nxt``."""
        self.state = torch.where(done, self.draw_start(uniform, wanted), nxt)
        self.steps = torch.where(done, 0, self.steps)

    def executed(self, action: torch.Tensor, uniform: torch.Tensor) -> torch.Tensor:
        """The actions executed for the chosen ones under ``env.slip`` (HopperEnv.slipped's rule,
        Eq. 3), from ``uniform [K, N, 2]``: with probability ``slip`` (first column) the move is one
        of the three other actions, uniformly (second column: ``action + 1 + floor(3 u) mod 4``)."""
        slips = uniform[..., 0] < self.slip
        shift = 1 + (uniform[..., 1] * 3).long().clamp_(max=2)
        return torch.where(slips, (action + shift) % 4, action)

    def step(self, action: torch.Tensor, slip_uniform: torch.Tensor | None = None) -> tuple[torch.Tensor, ...]:
        """One step of every rover (``action [K, N]``): ``(next cells, rewards, terminated, reached
        the goal, done, moves)``, ``moves`` the executed moves' rows ``cell * 4 + action`` of the
        flat tables; ``slip_uniform [K, N, 2]`` (with ``env.slip > 0``) draws the slips."""
        if self.slips:
            action = self.executed(action, slip_uniform)
        at = torch.add(action, self.state, alpha=NUM_ACTIONS)  # one flat index for the [cells * actions] tables
        nxt, reward = self.flat_next.take(at), self.flat_reward.take(at)
        term, success = self.flat_terminal.take(at), self.flat_success.take(at)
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
        self.net = stack_qnets(nets, str(a.activation))  # StackedQNet, or StackedQTable for agent.table
        actor = make_actor(self.net, rovers.envs[0].action_spec_unbatched)
        self.loss, self.updater = make_loss(a, actor, self.net)  # GroupDQNLoss + Hard/SoftUpdate (TorchRL's nodes)
        with torch.no_grad():  # the target starts as the online net, or as the warm start's target
            self.loss.target.flat.copy_(self.net.flat_from([t.state_dict() for t in targets]))
        self.optim = make_optimizer(a, self.loss)
        # agent.lr_end: the step size of update u is lr + (lr_end - lr) min(1, u / lr_anneal_steps),
        # written into the optimiser's param_groups before each step (torch.optim's own way to set
        # it). A closed form of the update count rather than an lr_scheduler: the count is already
        # in every checkpoint, so a resumed group continues the schedule exactly with no scheduler
        # state to save per agent (one schedule serves the K agents: they share their settings).
        lr_end = a.get("lr_end")
        self.lr_schedule = None if lr_end is None else (float(a.lr), float(lr_end), int(a.lr_anneal_steps))
        self.gamma = float(a.gamma)
        self.batch_size = int(a.batch_size)
        self.updates_per_frame = int(a.updates_per_batch)
        self.learning_starts = max(int(a.learning_starts), self.batch_size)
        # the learning cadence (agent.learn_every) and ε schedule (per update, or per frame)
        self.learn_every = int(a.get("learn_every", 1))
        self.eps_per_frame = str(a.get("eps_anneal_per", "update")) == "frame"
        if r.kind == "prioritized":  # replay.sampling: TorchRL's independent draws, or Eq. 17's segments
            segments = r.get("sampling", "independent") == "segments"
            kind = BatchedSegmentSampler if segments else BatchedPrioritizedSampler
            sampler = kind(k, int(r.size), float(r.alpha), float(r.beta), float(r.eps), clip=r.get("priority_clip"),
                           new_priority=str(r.get("new_priority", "seen")))
        else:
            sampler = BatchedUniformSampler()
        # agent.dedup_weights: each sampled move weighted by 1 / its copies in the minibatch
        self.dedup = bool(a.get("dedup_weights", False))
        self.fields = TransitionFields(obs_dim, with_move=self.dedup)
        self.replay = GroupReplayBuffer(k, int(r.size), self.fields.width, self.batch_size, sampler)
        # every move's replay row (cell * 4 + action, Rovers' flat order), so storing a frame is one
        # look-up and one write instead of a write per field (size: 4 rows per cell, small beside
        # the replay memory's capacity rows); the reward is the one the agent learns from
        # TD target: r + discount * Q_target(s', a*); agent.terminal_mask=false: γ on terminal moves too
        discount = discounts(self.gamma, rovers.flat_terminal, bool(a.get("terminal_mask", True)))
        cells = len(rovers.obs)
        local_cell = torch.arange(cells) - torch.repeat_interleave(rovers.offset, rovers.sizes)
        self.transitions = self.fields.rows(
            rovers.obs.repeat_interleave(NUM_ACTIONS, 0), torch.arange(NUM_ACTIONS).repeat(cells),
            rovers.flat_learning_reward, rovers.obs[rovers.flat_next], discount,
            move=local_cell.repeat_interleave(NUM_ACTIONS) * NUM_ACTIONS + torch.arange(NUM_ACTIONS).repeat(cells))
        self.slips = rovers.slips
        self.eps_init = torch.tensor(float(a.eps_init), dtype=torch.float32)
        self.eps_end = torch.tensor(float(a.eps_end), dtype=torch.float32)
        self.eps_delta = (self.eps_init - self.eps_end) / int(a.eps_anneal_steps)  # as EGreedyModule.step
        self.eps = self.eps_init.expand(k).clone()
        self.updates = 0
        self.loss_sum = torch.zeros(k, dtype=torch.float64)

    def lr_at(self, updates: int) -> float:
        """The step size of the update after ``updates`` updates (``agent.lr_end``'s linear schedule)."""
        lr, lr_end, steps = self.lr_schedule
        return lr + (lr_end - lr) * min(1.0, updates / steps)

    def step_eps(self, steps: int = 1) -> None:
        """EGreedyModule.step's arithmetic (``steps`` times): ε down by one step, not below ``eps_end``."""
        for _ in range(steps):
            self.eps = torch.maximum(self.eps_end, self.eps - self.eps_delta)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, coin: torch.Tensor, random_action: torch.Tensor) -> torch.Tensor:
        """ε-greedy actions ``[K, N]`` for ``obs [K, N, D]``: ``random_action`` (long) where
        ``coin < ε``, else the greedy one."""
        greedy = self.net(obs).argmax(-1)
        return torch.where(coin < self.eps[:, None], random_action, greedy)

    def store(self, moves: torch.Tensor, action: torch.Tensor) -> tuple[int | torch.Tensor, torch.Tensor, ...]:
        """Store the step's transitions (``moves [K, N]``: the executed moves, :meth:`Rovers.step`;
        ``action``: the chosen actions, which differ under ``env.slip``); returns the slot (one rover)
        or slots ``[N]``, and the stored rewards, next observations ``[K, N, D]`` and discounts ``[K, N]``."""
        rows = self.transitions[moves]
        if self.slips:  # the agent learns from the action it chose, the move from the one executed
            rows[..., self.fields.action_column] = action.float()
        slot = self.replay.add(rows[:, 0]) if rows.shape[1] == 1 else self.replay.add_many(rows)
        f = self.fields
        return slot, rows[..., f.reward_column], rows[..., f.next_obs_columns], rows[..., f.discount_column]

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
        if self.dedup:
            dup = duplicate_weights(f["move"][:, :b])
            weight = dup if weight is None else dup * weight
        loss, per_agent, y, td = self.loss.terms(f["obs"], f["action"][:, :b], f["reward"], f["next_obs"],
                                                 f["discount"], weight, rides=rows.shape[1] - b)
        self.optim.zero_grad()
        loss.backward()
        if self.lr_schedule is not None:
            for group in self.optim.param_groups:
                group["lr"] = self.lr_at(self.updates)
        self.optim.step()
        if self.replay.prioritized:
            self.replay.update_priority(index, td.abs())
        self.updater.step()  # TorchRL's Hard/SoftUpdate: acts on every target_update_interval-th call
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
    fixed_point: FixedPointCheck | None = None  # eval.stop_rule=fixed_point: the last check
    summary: dict | None = None  # set when the agent stopped (its stopping rule) or the run ended
    closed: bool = False

    def close(self) -> None:
        if not self.closed:
            self.closed = True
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
    not run, :class:`TrainingInterrupted` after SIGINT/SIGTERM (every job then has a resumable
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
    logs: list[AgentLog] = []
    try:
        with StopOnSignal() as stop:
            # the run files open under the handler: a signal from the moment they exist stops the
            # group at its first batch with a resumable checkpoint, never half-written files
            logs = _open_logs(jobs)
            run = _GroupRun(jobs, rovers, learners, logs, stop)
            if states is not None:
                run.load_states(states)
            else:
                run.prefill()
            run.loop()
            stop.saving = True  # from here on a signal no longer stops anything: finishing is quicker
            if stop.requested and run.frames < run.total and run.running():
                run.checkpoint("interrupted")
                raise TrainingInterrupted(str(stop.signal_name), run.frames, run.total)
            run.finish()
    finally:
        for log in logs:
            log.close()
    return [log.summary for log in logs]


class _GroupRun:
    """The lockstep loop: act -> step -> store -> (every ``collector.steps_per_batch`` steps) learn
    -> track -> evaluate -> stop? A step moves each agent's ``env.num_envs`` rovers once: N frames."""

    def __init__(self, jobs: list[Job], rovers: Rovers, learners: Learners, logs: list[AgentLog],
                 stop: StopOnSignal) -> None:
        self.jobs, self.rovers, self.learners, self.logs, self.stop = jobs, rovers, learners, logs, stop
        cfg = jobs[0].cfg
        self.cfg, self.k, self.n = cfg, len(jobs), rovers.n
        self.total = int(cfg.collector.total_frames)
        self.batch_steps = int(cfg.collector.steps_per_batch)
        self.batch_frames = self.n * self.batch_steps
        # one rover, one frame per batch (the paper's agent): the new transition's TD target rides
        # along in the first update's minibatch pass instead of a pass of its own
        self.rides = self.batch_frames == 1
        self.eval_every = int(cfg.eval.every_frames)
        self.ckpt_every = int(cfg.checkpoint.every_frames)
        cap = cfg.eval.get("max_steps")  # greedy-path cap: None the episode cap, 0 until it ends or revisits a cell
        self.eval_cap = [None if cap is None else (e.terrain.levels.size if int(cap) == 0 else int(cap))
                         for e in rovers.envs]
        self.stop_rule = str(cfg.eval.get("stop_rule", "stable"))
        self.stop_when_stable = int(cfg.eval.stop_when_stable)
        tol = cfg.eval.get("value_tol")
        self.value_tol = None if tol is None else float(tol)
        self.frames = 0
        # the β schedule's settings read once: an OmegaConf attribute read per frame costs more than the
        # schedule itself
        self.beta_schedule = SimpleNamespace(**{key: cfg.replay.get(key) for key in
                                                ("beta", "beta_end", "beta_anneal_frames", "beta_increment")})
        self.generators = [torch.Generator().manual_seed(int(j.cfg.seed)) for j in jobs]
        # per agent and step: N ε coins, N random actions, N start draws, the minibatches' draws,
        # then (with env.slip) 2 N slip draws -- for one rover the layout of every earlier version
        n = self.n
        self.columns = RANDOM_COLUMNS * n + learners.batch_size * learners.updates_per_frame
        self.slip_column = self.columns
        self.columns += 2 * n * rovers.slips
        self.block: torch.Tensor | None = None
        self.block_actions: torch.Tensor | None = None
        self.ret = torch.zeros(self.k, n)
        self.qtarget = torch.zeros(self.k, n)
        self.loss_mark = torch.zeros(self.k, n, dtype=torch.float64)
        self.count_mark = torch.zeros(self.k, n, dtype=torch.int64)
        self.recording = any(str(j.cfg.record.mode).lower() != "off" for j in jobs)
        self.agents = torch.arange(self.k)
        # eval.stop_rule=fixed_point: the moves each agent has tried (flat over the group's tables);
        # their outcomes are the maps' own (deterministic moves), so this mask is the whole model.
        # agent.value_sweeps: Bellman backups of each Q table over those moves at every evaluation;
        # agent.explore=untried: random moves pick among a cell's untried ones first
        self.sweeps = int(cfg.agent.get("value_sweeps", 0) or 0)
        self.explore_untried = str(cfg.agent.get("explore", "uniform")) == "untried"
        needs_model = self.stop_rule == "fixed_point" or bool(self.sweeps)  # the tried moves' outcomes too
        self.tried: torch.Tensor | None = None
        if needs_model or self.explore_untried:
            self.tried = torch.zeros(rovers.flat_next.numel(), dtype=torch.bool)
        if needs_model:
            if rovers.slips:
                what = "eval.stop_rule=fixed_point" if self.stop_rule == "fixed_point" else "agent.value_sweeps"
                raise HopperError(f"{what} needs deterministic moves (env.slip=0)")
            gamma = learners.gamma
            self.upper = [untried_bound(e.rewards, j.cfg.agent, e.terrain, gamma) for e, j in zip(rovers.envs, jobs,
                                                                                                    strict=True)]
            # each agent's known MDP, built once: its map's outcome tables, and as `tried` a view of
            # its slice of self.tried (marked per step, restored by load_states)
            self.models = []
            for k, e in enumerate(rovers.envs):
                at, cells = int(rovers.offset[k]), e.terrain.levels.size
                rows = slice(at, at + cells)
                model = TransitionModel.of_moves(rovers.next_state[rows] - at, rovers.learning_reward[rows],
                                                 rovers.terminal[rows])
                model.tried = self.tried_of(k)
                self.models.append(model)
        if bool(rovers.random_start.any()):  # a fresh start's first episodes start anywhere too
            first = torch.stack([torch.rand(n, generator=g) for g in self.generators])
            rovers.state = rovers.draw_start(first)
        # each agent's first rover's cells in its current episode (local indices), for recorded
        # trajectories: one indexed write per step instead of K Python appends
        self.history = torch.zeros(int(rovers.max_steps.max()) + 1, self.k, dtype=torch.int64)
        self.history[0] = rovers.state[:, 0] - rovers.offset
        self.t0 = time.perf_counter()
        self.wall = 0.0

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def running(self) -> bool:
        """Whether any agent is still training (not stopped by its stopping rule)."""
        return any(log.summary is None for log in self.logs)

    # -- checkpoints --------------------------------------------------------------------------------
    def agent_state(self, k: int) -> dict:
        """What agent k's resume needs beyond its networks: its slice of every piece of run state,
        as tensors and plain containers (a checkpoint is data: ``torch.load(weights_only=True)``)."""
        rv, log = self.rovers, self.logs[k]
        step = self.frames // self.n
        mid_block = step % BLOCK_FRAMES != 0 and self.block is not None
        return {
            "engine": ENGINE, "frames": self.frames, "resumes": log.resumes, "elapsed": self.elapsed(),
            "group": {"size": self.k, "index": k, "members": [str(j.run_dir) for j in self.jobs]},
            "learner": self.learners.state_of(k),
            "rovers": {"cells": (rv.state[k] - rv.offset[k]).clone(), "steps": rv.steps[k].clone()},
            "episode": {"return": self.ret[k].clone(), "qtarget": self.qtarget[k].clone(),
                        "loss_mark": self.loss_mark[k].clone(), "count_mark": self.count_mark[k].clone(),
                        "history": self.history[:, k].clone()},
            "tried": None if self.tried is None else self.tried_of(k).clone(),
            # the agent's random stream: its generator, and the block of draws in use (if any)
            "rng": self.generators[k].get_state(), "block": self.block[:, k].clone() if mid_block else None,
            "log": {"episodes": log.episodes, "first_success": log.first_success, "evals": log.convergence.evals,
                    "values": log.values},
            "csv_rows": {"episodes": log.episodes, "evals": len(log.convergence.evals)},
        }

    def tried_of(self, k: int) -> torch.Tensor:
        """Agent k's slice of :attr:`tried` (a view), ``[cells_k, 4]``."""
        env, at = self.rovers.envs[k], int(self.rovers.offset[k]) * NUM_ACTIONS
        return self.tried[at: at + env.terrain.levels.size * NUM_ACTIONS].view(-1, NUM_ACTIONS)

    def load_states(self, states: list[dict]) -> None:
        """Put the run back where the agents' checkpoints (:meth:`agent_state`) left it; the learners
        were restored before (:meth:`Learners.load_states`)."""
        rv = self.rovers
        try:
            self.frames = int(states[0]["frames"])
            rv.state = torch.stack([s["rovers"]["cells"] for s in states]) + rv.offset[:, None]
            rv.steps = torch.stack([s["rovers"]["steps"] for s in states])
            self.ret = torch.stack([s["episode"]["return"] for s in states])
            self.qtarget = torch.stack([s["episode"]["qtarget"] for s in states])
            self.loss_mark = torch.stack([s["episode"]["loss_mark"] for s in states])
            self.count_mark = torch.stack([s["episode"]["count_mark"] for s in states])
            self.history = torch.stack([s["episode"]["history"] for s in states], 1)
            if self.tried is not None:
                for k, s in enumerate(states):
                    self.tried_of(k).copy_(s["tried"])
            for g, s in zip(self.generators, states, strict=True):
                g.set_state(s["rng"])
            if (self.frames // self.n) % BLOCK_FRAMES:
                self.block = torch.stack([s["block"] for s in states], 1)
                self.block_actions = self.actions_of(self.block)
            for log, s in zip(self.logs, states, strict=True):
                log.episodes, log.first_success = int(s["log"]["episodes"]), s["log"]["first_success"]
                log.convergence.evals = list(s["log"]["evals"])
                log.values = s["log"]["values"]
            self.t0 = time.perf_counter() - float(states[0]["elapsed"])  # seconds columns continue
        except RESTORE_ERRORS as exc:
            raise damaged(self.jobs[0].run_dir / CHECKPOINT, exc) from None

    def checkpoint(self, status: str, k: int | None = None, summary: dict | None = None) -> None:
        """Every running agent's (or agent k's) ``checkpoint.pt``, atomically: ``periodic`` and
        ``interrupted`` ones hold what a resume restores; a ``finished`` one the summary."""
        for i in range(self.k) if k is None else [k]:
            if k is None and self.logs[i].summary is not None:
                continue  # stopped by its rule: its finished checkpoint stays
            job, learner = self.jobs[i], self.learners
            atomic_save({
                "format": FORMAT, "config": OmegaConf.to_container(job.cfg, resolve=True),
                "qnet": learner.net.state_dict_of(i), "target": learner.net.state_dict_of(i, learner.loss.target.flat),
                "optimizer": learner.optimizer_state_of(i), "epsilon": float(learner.eps[i]),
                "frames": self.frames, "episodes": self.logs[i].episodes, "obs_dim": int(self.rovers.obs.shape[1]),
                "terrain": terrain_state(job.inputs.terrain), "status": status, "signal": self.stop.signal_name,
                "summary": summary, "resume": None if status == "finished" else self.agent_state(i),
            }, job.run_dir / CHECKPOINT)

    # -- the loop -----------------------------------------------------------------------------------
    def actions_of(self, block: torch.Tensor) -> torch.Tensor:
        """The random actions ``[..., K, N]`` a block of draws gives (its second group of N columns)."""
        return uniform_actions(block[..., self.n: 2 * self.n])

    def untried_actions(self, uniform: torch.Tensor, uniform_action: torch.Tensor) -> torch.Tensor:
        """``agent.explore=untried``: each rover's random move (:func:`aimed_actions`) at its cell."""
        return aimed_actions(~self.tried.view(-1, NUM_ACTIONS)[self.rovers.state], uniform, uniform_action)

    def draws(self) -> tuple[torch.Tensor, torch.Tensor]:
        """This step's uniform draws ``[K, columns]``, each row from its own agent's generator, and
        the random actions ``[K, N]`` they give (converted a block at a time)."""
        t = (self.frames // self.n) % BLOCK_FRAMES
        if t == 0:
            self.block = torch.stack([torch.rand(BLOCK_FRAMES, self.columns, generator=g) for g in self.generators], 1)
            self.block_actions = self.actions_of(self.block)
        return self.block[t], self.block_actions[t]

    def prefill(self) -> None:
        """``agent.prefill_frames`` (§4.1.2's pre-training: "up to 200 000 states are explored
        initially ... to enrich the memory"): before frame 0, every rover moves uniformly at random
        that many times, episodes restarting as in training, and each move is stored in its agent's
        memory (with PER's new-transition priority). Nothing learns, nothing is logged and no frame
        is counted; ε, the frame budget and the rovers' starts are those of a run without it. The
        draws come from each agent's own generator, so the contract stays: the same config and seed,
        the same run."""
        frames = int(self.cfg.agent.get("prefill_frames", 0) or 0)
        if frames <= 0:
            return
        rv, ln, n = self.rovers, self.learners, self.n
        start_state, start_steps = rv.state.clone(), rv.steps.clone()
        width = 2 * n + 2 * n * rv.slips  # per step: N actions, N start draws, (2 N slip draws)
        for first in range(0, -(-frames // n), BLOCK_FRAMES):
            steps = min(BLOCK_FRAMES, -(-frames // n) - first)
            block = torch.stack([torch.rand(steps, width, generator=g) for g in self.generators], 1)
            actions = uniform_actions(block[..., :n])  # the block's actions at once: [steps, K, N]
            for u, action in zip(block, actions, strict=True):  # [K, width], [K, N]
                slips = u[:, 2 * n:].reshape(self.k, n, 2) if rv.slips else None
                nxt, _, _, _, done, moves = rv.step(action, slips)
                ln.store(moves, action)
                rv.restart(nxt, done, u[:, n: 2 * n])
        rv.state, rv.steps = start_state, start_steps

    def loop(self) -> None:
        rv, ln, n = self.rovers, self.learners, self.n
        bar = tqdm(total=self.total * self.k, initial=self.frames * self.k, unit="frame", disable=not self.cfg.progress,
                   dynamic_ncols=True, mininterval=0.5 if sys.stderr.isatty() else 10.0)
        obs = rv.observe(rv.state)
        next_eval = (self.frames // self.eval_every + 1) * self.eval_every
        next_ckpt = (self.frames // self.ckpt_every + 1) * self.ckpt_every if self.ckpt_every else 0
        learn_at = RANDOM_COLUMNS * n
        steps = 0
        # SIGINT/SIGTERM stops the group at the end of a batch
        while (self.frames < self.total and self.running()
               and not (self.stop.requested and steps % self.batch_steps == 0)):
            u, random_action = self.draws()
            if self.explore_untried:
                random_action = self.untried_actions(u[:, n: 2 * n], random_action)
            action = ln.act(obs, u[:, :n], random_action)
            slips = u[:, self.slip_column:].reshape(self.k, n, 2) if rv.slips else None
            nxt, reward, _, success, done, moves = rv.step(action, slips)
            slot, stored_reward, next_obs, discount = ln.store(moves, action)
            if self.tried is not None:
                self.tried[moves.reshape(-1)] = True
            self.frames += n
            steps += 1
            y = None
            if steps % self.batch_steps == 0:  # a batch ends: learn
                learning = len(ln.replay) >= ln.learning_starts
                if (learning and ln.updates_per_frame
                        and self.frames // ln.learn_every != (self.frames - self.batch_frames) // ln.learn_every):
                    b = ln.batch_size
                    for i in range(ln.updates_per_frame):
                        if ln.replay.prioritized:  # per minibatch: replay.beta_increment counts them
                            anneal_beta(ln.replay, self.beta_schedule, self.frames, self.total,
                                        samples=ln.updates + 1)
                        ride = slot if i == 0 and self.rides else None
                        out = ln.learn(u[:, learn_at + i * b: learn_at + (i + 1) * b], ride)
                        y = out[:, None] if ride is not None else y
                if learning and ln.eps_per_frame:  # agent.eps_anneal_per=frame: ε stepped once per frame
                    ln.step_eps(self.batch_frames)
            if y is None:  # with several frames per batch: the TD targets before this batch's updates
                y = ln.td_target(stored_reward, next_obs, discount)
            if self.track(reward, y, nxt, success, done):  # an episode ended: new start cells there
                wanted = ~self.tried.view(-1, NUM_ACTIONS).all(-1) if self.explore_untried else None
                rv.restart(nxt, done, u[:, 2 * n: 3 * n], wanted)
                obs = rv.observe(rv.state)
                if self.recording:
                    self.history[0] = torch.where(done[:, 0], rv.state[:, 0] - rv.offset, self.history[0])
            else:  # the next observation is the next step's observation
                rv.state, obs = nxt, next_obs
            if steps % self.batch_steps:
                continue
            if self.frames >= next_eval:
                next_eval = (self.frames // self.eval_every + 1) * self.eval_every
                self.evaluate()
            if self.frames // 1000 != (self.frames - self.batch_frames) // 1000:
                bar.update(self.k * (self.frames - bar.n // self.k))
            if self.ckpt_every and self.frames >= next_ckpt and self.frames < self.total:
                next_ckpt = (self.frames // self.ckpt_every + 1) * self.ckpt_every
                self.checkpoint("periodic")
        self.wall = time.perf_counter() - self.t0
        bar.close()

    def track(self, reward: torch.Tensor, y: torch.Tensor, nxt: torch.Tensor, success: torch.Tensor,
              done: torch.Tensor) -> bool:
        """Running returns and accumulated Qtargets (``[K, N]``); a row per finished episode (in
        rover order). Whether any episode ended."""
        self.ret += reward
        self.qtarget += y
        rv = self.rovers
        if self.recording:
            self.history[rv.steps[:, 0], self.agents] = nxt[:, 0] - rv.offset
        if not bool(done.any()):
            return False
        ln, seconds = self.learners, round(time.perf_counter() - self.t0, 3)
        rows: dict[int, list[dict]] = {}
        for k, i in done.nonzero().tolist():
            log = self.logs[k]
            if log.summary is not None:  # stopped by its rule: its outputs are final
                continue
            count = ln.updates - int(self.count_mark[k, i])
            loss = float(ln.loss_sum[k] - self.loss_mark[k, i]) / count if count else math.nan
            log.episodes += 1
            row = {"episode": log.episodes, "frames": self.frames, "seconds": seconds,
                   "steps": int(rv.steps[k, i]), "return": float(self.ret[k, i]), "success": int(success[k, i]),
                   "epsilon": float(ln.eps[k]), "loss": float(loss), "qtarget": float(self.qtarget[k, i])}
            if row["success"] and log.first_success is None:
                log.first_success = {"frames": self.frames, "episode": log.episodes, "seconds": seconds}
            if self.recording and i == 0:  # the first rover's trajectory, for the recording
                cells = self.history[: row["steps"] + 1, k].tolist()
                row["_trajectory"] = [log.job.inputs.terrain.cell(c) for c in cells]
            rows.setdefault(k, []).append(row)
        for k, agent_rows in rows.items():
            self.logs[k].sinks.episodes(agent_rows)
        self.ret[done] = 0.0
        self.qtarget[done] = 0.0
        self.loss_mark = torch.where(done, ln.loss_sum[:, None], self.loss_mark)
        self.count_mark[done] = ln.updates
        return True

    @torch.no_grad()
    def evaluate(self) -> None:
        """Every running agent's greedy path from one forward pass over all agents' observation
        tables (after ``agent.value_sweeps``' backups of the Q tables); then each agent's stopping rule."""
        if self.sweeps:
            tables = self.learners.net.table()  # [K, rows, 4], a view of the parameter
            for k, log in enumerate(self.logs):
                if log.summary is None:
                    self.models[k].sweep(tables[k, : self.models[k].cells], self.learners.gamma, self.sweeps)
        q_all = self.learners.net(self.rovers.eval_obs)
        seconds = round(time.perf_counter() - self.t0, 3)
        for k, log in enumerate(self.logs):
            if log.summary is not None:
                continue
            env, plan = self.rovers.envs[k], log.job.inputs.plan
            q = q_all[k, : env.observations.shape[0]]
            greedy = greedy_rollout(q, env, self.learners.gamma, max_steps=self.eval_cap[k])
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
            if self.should_stop(k, q):
                self.end_agent(k, stopped_early=True)

    def should_stop(self, k: int, q: torch.Tensor) -> bool:
        """Agent k's stopping rule (``eval.stop_rule``), after an evaluation. ``stable``: the greedy
        path (and, with ``eval.value_tol``, the start's value) unchanged for ``eval.stop_when_stable``
        evaluations (0: never). ``fixed_point``: the greedy path reaches the goal and Q is a Bellman
        fixed point over every move a path from the start can make, all of them tried
        (:mod:`hopper_rl.train.stopping`)."""
        log = self.logs[k]
        if self.stop_rule == "fixed_point":
            env = self.rovers.envs[k]
            start = env.terrain.index(env.terrain.start)
            log.fixed_point = self.models[k].check(q, self.learners.gamma, start, self.upper[k])
            return bool(log.greedy.reached) and log.fixed_point.holds(self.value_tol)
        return bool(self.stop_when_stable) and log.convergence.settled_for(self.value_tol) >= self.stop_when_stable

    def end_agent(self, k: int, stopped_early: bool) -> None:
        """Agent k's run is over (its stopping rule, or the frames): its summary, finished
        checkpoint and ``summary.json``, written now; the group trains on without it."""
        log = self.logs[k]
        wall = max(time.perf_counter() - self.t0 if stopped_early else self.wall, 1e-9)
        j, plan, greedy = log.job, log.job.inputs.plan, log.greedy
        log.summary = {
            "run_name": j.run_name, "terrain": j.inputs.terrain.name, "agent": str(j.cfg.agent.name),
            "replay": str(j.cfg.replay.kind), "seed": int(j.cfg.seed),
            "frames": self.frames, "episodes": log.episodes, "updates": self.learners.updates,
            "wall_seconds": round(wall, 3), "frames_per_second": round(self.frames / wall, 1),
            "stopped_early": stopped_early, "first_success": log.first_success,
            "converged_episode": log.convergence.converged_episode(),
            **oracle_scores(greedy, plan),
            "resumes": log.resumes,
            # eval.stop_rule=fixed_point: what the last check found (null for the stable rule)
            "stop_rule": self.stop_rule, "fixed_point": None if log.fixed_point is None else asdict(log.fixed_point),
            # the group: wall_seconds and frames_per_second above are the group's, per agent
            "vectorized": {"agents": self.k, "aggregate_frames_per_second": round(self.k * self.frames / wall, 1)},
        }
        self.checkpoint("finished", k, log.summary)
        write_json(j.run_dir / SUMMARY, log.summary)
        log.close()

    def finish(self) -> None:
        """The agents still running at the end of the frames: a last evaluation, and their outputs."""
        ending = [k for k, log in enumerate(self.logs) if log.summary is None]
        if ending and (not self.logs[ending[0]].convergence.evals
                       or self.logs[ending[0]].convergence.evals[-1]["frames"] != self.frames):
            self.evaluate()  # (its stopping rule may end an agent here too: then stopped early, at the end)
        for k in ending:
            if self.logs[k].summary is None:
                self.end_agent(k, stopped_early=False)
