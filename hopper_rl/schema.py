"""The config's typed schemas: one dataclass per topic, registered in Hydra's ConfigStore, and the
checks that types cannot say (ranges, choices, rules across keys), each next to its schema.

Every group and settings block of ``conf/`` starts from its schema (the YAML's defaults list names
it), so Hydra refuses, while composing, a key a schema does not have (``agent.lrr=0.1``) and a value
of the wrong type (``env.num_envs=x``), with its own message; the entry points print it as one line
with the closest valid name (:mod:`hopper_rl.cli`). A key added with ``+`` (``+agent.init=PATH``)
is still accepted, as Hydra's ``+`` says. The top level is typed too: each entry point's primary
config names its schema (:class:`RunConfig` for run and plan, :class:`EvaluateConfig` ... with the
entry point's own keys), so ``sed=1`` or ``seed=x`` fails while composing as ``agent.lrr=0.1`` does.

The YAML files hold the values: every field here is ``MISSING``, so the schema adds no key and no
value to what the files compose to (``tests/test_exp_names.py``) and a value lives in one place. A
new key is one line in its dataclass (``weight_init: str = MISSING``) and its value in the YAML.

Names: TorchRL registers ConfigStore groups called ``env``, ``collector`` and ``checkpoint``
(:mod:`hopper_rl.agents.nodes`), so ours are stored under :data:`GROUP` (``hopper_schema/...``).

No ``from __future__ import annotations``: OmegaConf reads these annotations as types.
"""

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from hopper_rl.config import TORCHRL_NODES
from hopper_rl.env.observations import OBSERVATIONS
from hopper_rl.env.rules import OFF_MAP_MODES
from hopper_rl.errors import HopperError
from hopper_rl.record import MODES as RECORD_MODES

GROUP = "hopper_schema"

# Names the factories accept, spelled here because those modules import torch
# (tests/test_run.py checks that they agree).
START_MODES = ("fixed", "random")  # hopper_env.START_MODES
REPLAY_KINDS = ("uniform", "prioritized")  # agents.replay.make_replay
EXPLORE = ("uniform", "untried")  # agent.explore, read by hopper_rl.train.engine
STOP_RULES = ("stable", "fixed_point")  # eval.stop_rule, read by hopper_rl.train.loop.should_stop
OPTIMIZER_NAMES = ("adam", "rmsprop", "rmsprop_tf1", "sgd")  # agents.loss.OPTIMIZERS
ACTIVATION_NAMES = ("elu", "relu", "tanh")  # agents.networks.ACTIVATIONS
LOSS_REDUCTIONS = ("mean", "sum")
DUELING_FORMS = ("mean", "paper")  # agents.networks.DUELING_FORMS, which would import torch
SAMPLINGS = ("independent", "segments")  # agents.segment_sampler.SAMPLINGS, which would import torch
EPS_ANNEAL_PER = ("update", "frame")  # agent.eps_anneal_per, read by train.engine
WEIGHT_INITS = ("torch", "tutorial")  # agents.networks.WEIGHT_INITS
NEW_PRIORITIES = ("seen", "tree")  # agents.batched.NEW_PRIORITIES
# The DQN tutorial's PER readings (experiments/screens/tutorial.md) and their defaults: other values
# need replay=prioritized.
PER_READINGS = {"replay.priority_clip": None, "replay.beta_increment": None, "replay.new_priority": "seen"}


# -- reading a value for a check (a config built by hand, or read back from a checkpoint, is not typed) --

def _get(cfg: DictConfig, key: str) -> Any:
    return OmegaConf.select(cfg, key, default=None)


def _number(cfg: DictConfig, key: str) -> float:
    value = _get(cfg, key)
    if isinstance(value, bool):  # YAML's true/false would pass float() as 1/0
        raise HopperError(f"{key} must be a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise HopperError(f"{key} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise HopperError(f"{key} must be a finite number, got {value!r}")
    return number


def _integer(cfg: DictConfig, key: str) -> int:
    number = _number(cfg, key)
    if number != int(number):
        raise HopperError(f"{key} must be an integer, got {_get(cfg, key)!r}")
    return int(number)


def _one_of(cfg: DictConfig, key: str, names: tuple[str, ...], optional: bool = False) -> None:
    value = _get(cfg, key)
    if not (optional and value is None) and value not in names:
        raise HopperError(f"{key} must be one of {names}, got {value!r}")


def _typed(key: str, node: Any, schema: type) -> None:
    """``node`` merged onto ``schema`` (for a block a schema cannot type while composing): a key it
    lacks or a value of the wrong type is OmegaConf's own message, with the closest valid key."""
    from hopper_rl.cli import closest

    try:
        OmegaConf.merge(OmegaConf.structured(schema), node)
    except OmegaConfBaseException as exc:
        message = f"{key}: {str(exc).splitlines()[0]}"
        bad = getattr(exc, "key", None)
        hint = closest(str(bad), [f.name for f in fields(schema)]) if bad is not None and "not in" in message else None
        raise HopperError(message + (f"; did you mean {key}.{hint}?" if hint else "")) from None


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise HopperError(message)


# -- terrain (conf/terrain/*.yaml) ------------------------------------------------------------------

@dataclass
class Perturb:
    percent: float = MISSING  # % of cells changed by +-1 level (§4.2.2)
    seed: int = MISSING  # which cells and signs


@dataclass
class TerrainBase:
    _target_: str = MISSING  # the generator (hopper_rl.terrain)
    start: list[int] | None = MISSING  # cell [x, y]
    goal: list[int] | None = MISSING
    perturb: Perturb = field(default_factory=Perturb)


@dataclass
class GridTerrain(TerrainBase):  # the generated maps: their size in cells
    height: int = MISSING
    width: int = MISSING


@dataclass
class SurfaceTerrain(GridTerrain):  # terrain=A | B
    l: float = MISSING  # noqa: E741  (bouncing height, §2.1)
    scale: float = MISSING


@dataclass
class DiscreteTerrain(GridTerrain):  # terrain=discrete
    seed: int = MISSING
    plateaus: int = MISSING


@dataclass
class DiscretePaperTerrain(GridTerrain):  # terrain=discrete_paper
    seed: int = MISSING
    rectangles: int = MISSING
    min_side: int = MISSING
    max_side: int = MISSING
    down: float = MISSING


@dataclass
class BodyTerrain(GridTerrain):  # terrain=body (height, width: the window's cells)
    body: str = MISSING
    site: list[float] = MISSING  # [lat, lon] degrees
    window: float | None = MISSING  # m, a side
    l: float | None = MISSING  # noqa: E741
    gravity: bool = MISSING
    models: str | None = MISSING


@dataclass
class FileTerrain(TerrainBase):  # terrain=file
    path: str | None = MISSING


@dataclass
class Function:  # a Hydra node that instantiates to a function: the callable with no arguments bound
    _target_: str = MISSING
    _partial_: bool = MISSING


@dataclass
class GeneratedTerrain(TerrainBase):  # terrain=generated (hopper_rl.terrain.generated)
    index: int = MISSING  # which task of the split
    split: str = MISSING  # test | train
    height: int | None = MISSING
    width: int | None = MISSING
    family: str | None = MISSING  # null: any family
    seed: int = MISSING  # the distribution's seed
    accept: Function = field(default_factory=Function)  # the oracle's reachability check


# The terrain's own checks are its generator's (hopper_rl.terrain: the map, the cells): they need
# the map, so make_terrain makes them.


# -- env (conf/config.yaml: env) --------------------------------------------------------------------

@dataclass
class Rewards:
    walk: float = MISSING
    roll: float = MISSING
    hop: float = MISSING
    goal: float = MISSING
    hazard: float = MISSING


@dataclass
class Env:
    num_envs: int = MISSING
    max_steps: int = MISSING
    off_map: str = MISSING
    observation: str = MISSING
    patch_radius: int = MISSING
    start_mode: str = MISSING
    slip: float = MISSING
    reward: Rewards = field(default_factory=Rewards)


def check_env(cfg: DictConfig) -> None:
    # the rewards' signs are make_rewards' (hopper_rl.env), which every user of env.reward goes through
    _require(_integer(cfg, "env.num_envs") >= 1, f"env.num_envs must be >= 1, got {_get(cfg, 'env.num_envs')}")
    _require(_integer(cfg, "env.max_steps") >= 1, f"env.max_steps must be >= 1, got {_get(cfg, 'env.max_steps')}")
    _one_of(cfg, "env.off_map", OFF_MAP_MODES)
    _one_of(cfg, "env.observation", OBSERVATIONS)
    _one_of(cfg, "env.start_mode", START_MODES)
    _require(_get(cfg, "env.slip") is None or 0 <= _number(cfg, "env.slip") < 1,
             f"env.slip must be in [0, 1), got {_get(cfg, 'env.slip')}")


# -- collector, eval, record, checkpoint (conf/config.yaml) ------------------------------------------

@dataclass
class Collector:
    total_frames: int = MISSING
    steps_per_batch: int = MISSING


def check_collector(cfg: DictConfig) -> None:
    total = _integer(cfg, "collector.total_frames")
    _require(total > 0, f"collector.total_frames must be > 0, got {total}")
    _require(_integer(cfg, "collector.steps_per_batch") > 0, "collector.steps_per_batch must be > 0")


@dataclass
class Eval:
    every_frames: int = MISSING
    stop_when_stable: int = MISSING
    value_tol: float | None = MISSING
    stop_rule: str = MISSING
    max_steps: int | None = MISSING


def check_eval(cfg: DictConfig) -> None:
    value_tol = _get(cfg, "eval.value_tol")
    _require(_integer(cfg, "eval.every_frames") > 0, "eval.every_frames must be > 0")
    _require(_integer(cfg, "eval.stop_when_stable") >= 0, "eval.stop_when_stable must be >= 0")
    _require(value_tol is None or _number(cfg, "eval.value_tol") >= 0, "eval.value_tol must be >= 0 or null")
    _one_of(cfg, "eval.stop_rule", STOP_RULES)
    _require(_get(cfg, "eval.stop_rule") != "fixed_point" or value_tol is not None,
             "eval.stop_rule=fixed_point needs eval.value_tol (the Bellman residual it accepts)")
    _require(_get(cfg, "eval.max_steps") is None or _integer(cfg, "eval.max_steps") >= 0,
             f"eval.max_steps must be >= 0 or null, got {_get(cfg, 'eval.max_steps')}")


@dataclass
class Record:
    mode: str = MISSING
    path: str = MISSING
    trajectory_every: int = MISSING
    flush_every: int = MISSING
    connect_url: str = MISSING
    serve_port: int = MISSING


def check_record(cfg: DictConfig) -> None:
    _require(str(_get(cfg, "record.mode")).lower() in RECORD_MODES,
             f"record.mode must be one of {', '.join(RECORD_MODES)}; got {_get(cfg, 'record.mode')!r}")


@dataclass
class Checkpoint:
    every_frames: int = MISSING


def check_checkpoint(cfg: DictConfig) -> None:
    _require(_integer(cfg, "checkpoint.every_frames") >= 0,
             f"checkpoint.every_frames must be >= 0 (0: only at the end), got {_get(cfg, 'checkpoint.every_frames')}")


# -- agent (conf/agent/*.yaml; its TorchRL nodes conf/agent/torchrl/dqn.yaml) --------------------------
# The nodes' values are interpolations of the agent's keys; their fields are TorchRL's (a field
# TorchRL's node has but conf/ does not set is added with `+`, e.g.
# +agent.torchrl.optimizer.rmsprop.weight_decay=0.01, and checked by TorchRL's node when built).

@dataclass
class OptimizerNode:
    _target_: str = MISSING
    lr: float = MISSING
    foreach: bool = MISSING


@dataclass
class AdamNode(OptimizerNode):
    eps: float = MISSING


@dataclass
class RMSpropTF1Node:  # TF1's RMSProp (hopper_rl/agents/tf1_rmsprop.py), on torch's rmsprop fields
    _target_: str = MISSING
    lr: float = MISSING
    alpha: float = MISSING
    eps: float = MISSING


@dataclass
class Optimizers:  # agent.optimizer picks one
    rmsprop: OptimizerNode = field(default_factory=OptimizerNode)
    rmsprop_tf1: RMSpropTF1Node = field(default_factory=RMSpropTF1Node)
    adam: AdamNode = field(default_factory=AdamNode)
    sgd: OptimizerNode = field(default_factory=OptimizerNode)


@dataclass
class TargetNetUpdaterNode:
    _target_: str = MISSING
    value_network_update_interval: int = MISSING


@dataclass
class SoftTargetNetUpdaterNode:  # target_net_updater/soft's fields, built when agent.target_tau is set
    _target_: str = MISSING
    tau: float | None = MISSING


@dataclass
class LossNode:
    _target_: str = MISSING
    loss_function: str = MISSING
    delay_value: bool = MISSING
    double_dqn: bool = MISSING
    gamma: float = MISSING
    reduction: str | None = MISSING


@dataclass
class AgentTorchRL:
    optimizer: Optimizers = field(default_factory=Optimizers)
    target_net_updater: TargetNetUpdaterNode = field(default_factory=TargetNetUpdaterNode)
    soft_target_net_updater: SoftTargetNetUpdaterNode = field(default_factory=SoftTargetNetUpdaterNode)
    loss: LossNode = field(default_factory=LossNode)


@dataclass
class LearningReward:
    move_scale: float = MISSING
    step_cost: float = MISSING
    goal: float = MISSING
    hazard: float = MISSING


@dataclass
class TabularAgent:  # agent=tabular; the DQN family adds its network's keys (DQNAgent)
    name: str = MISSING
    double: bool = MISSING
    dueling: bool = MISSING
    gamma: float = MISSING
    hidden: list[int] = MISSING
    activation: str = MISSING
    bias: bool = MISSING
    table: bool = MISSING
    table_init: float = MISSING
    loss: str = MISSING
    loss_reduction: str = MISSING
    dedup_weights: bool = MISSING
    optimizer: str = MISSING
    lr: float = MISSING
    batch_size: int = MISSING
    eps_init: float = MISSING
    eps_end: float = MISSING
    eps_anneal_steps: int = MISSING
    target_update_interval: int = MISSING
    learning_starts: int = MISSING
    updates_per_batch: int = MISSING
    value_sweeps: int = MISSING  # Bellman backups of a Q table over the tried moves at each evaluation (0: none)
    explore: str = MISSING  # uniform | untried (random moves and exploring starts aim at moves not tried yet)
    learning_reward: LearningReward | None = MISSING
    torchrl: AgentTorchRL = field(default_factory=AgentTorchRL)


@dataclass
class DQNAgent(TabularAgent):  # agent=dqn | double | dueling | double_dueling
    # null here (the environment's reward). Typed Any, not LearningReward | None: OmegaConf 2.3
    # cannot merge a mapping into a structured node that is null (an AttributeError for
    # `agent.learning_reward={...}`), so check_agent merges it onto LearningReward instead.
    learning_reward: Any | None = MISSING
    dueling_form: str = MISSING
    layers_per_levels: int | None = MISSING
    learn_every: int = MISSING
    eps_anneal_per: str = MISSING
    weight_init: str = MISSING  # torch | tutorial (the DQN tutorial's N(0, 0.3) weights, 0.1 biases)
    terminal_mask: bool = MISSING  # false: no (1 - done) in the TD target (Eqs. 10-13 as printed)
    prefill_frames: int = MISSING  # random-action transitions stored before frame 0 (§4.1.2's pre-training)
    fourier_octaves: int = MISSING  # 0: the observation as it is | L: a fixed Fourier-feature encoding of it, L octaves
    lr_end: float | None = MISSING  # null: agent.lr throughout | a step size reached linearly ...
    lr_anneal_steps: int = MISSING  # ... after this many learning steps
    target_tau: float | None = MISSING  # null: the target copied (HardUpdate) | tau: moved tau of the way (SoftUpdate)


def check_agent(cfg: DictConfig) -> None:
    eps_init, eps_end = _number(cfg, "agent.eps_init"), _number(cfg, "agent.eps_end")
    gamma, lr = _number(cfg, "agent.gamma"), _number(cfg, "agent.lr")
    _require(0 <= eps_init <= 1, f"agent.eps_init must be in [0, 1], got {eps_init}")
    _require(0 <= eps_end <= 1, f"agent.eps_end must be in [0, 1], got {eps_end}")
    _require(_integer(cfg, "agent.eps_anneal_steps") >= 1, "agent.eps_anneal_steps must be >= 1")
    _require(_integer(cfg, "agent.updates_per_batch") >= 0, "agent.updates_per_batch must be >= 0")
    _require(_integer(cfg, "agent.learning_starts") >= 0, "agent.learning_starts must be >= 0")
    _require(_get(cfg, "agent.learn_every") is None or _integer(cfg, "agent.learn_every") >= 1,
             f"agent.learn_every must be >= 1, got {_get(cfg, 'agent.learn_every')}")
    _require(_get(cfg, "agent.prefill_frames") is None or _integer(cfg, "agent.prefill_frames") >= 0,
             f"agent.prefill_frames must be >= 0, got {_get(cfg, 'agent.prefill_frames')}")
    sweeps = _get(cfg, "agent.value_sweeps")
    _require(sweeps is None or _integer(cfg, "agent.value_sweeps") >= 0,
             f"agent.value_sweeps must be >= 0, got {sweeps}")
    _require(not sweeps or bool(_get(cfg, "agent.table")),
             "agent.value_sweeps backs up a Q table: it needs agent.table=true (a network has no table to sweep)")
    _one_of(cfg, "agent.explore", EXPLORE, optional=True)
    _one_of(cfg, "agent.eps_anneal_per", EPS_ANNEAL_PER, optional=True)
    _require(_integer(cfg, "agent.target_update_interval") >= 1, "agent.target_update_interval must be >= 1")
    if _get(cfg, "agent.target_tau") is not None:
        tau = _number(cfg, "agent.target_tau")
        _require(0 < tau <= 1, f"agent.target_tau must be in (0, 1], got {tau}")
    _require(0 < gamma <= 1, f"agent.gamma must be in (0, 1], got {gamma}")
    _require(lr > 0, f"agent.lr must be positive, got {lr}")
    if _get(cfg, "agent.lr_end") is not None:
        lr_end = _number(cfg, "agent.lr_end")
        _require(0 <= lr_end <= lr, f"agent.lr_end must be in [0, agent.lr={lr}], got {lr_end}")
        _require(_integer(cfg, "agent.lr_anneal_steps") >= 1,
                 f"agent.lr_end needs agent.lr_anneal_steps >= 1, got {_get(cfg, 'agent.lr_anneal_steps')}")
    _require(_integer(cfg, "agent.batch_size") >= 1,
             f"agent.batch_size must be >= 1, got {_get(cfg, 'agent.batch_size')}")
    hidden = _get(cfg, "agent.hidden")
    try:
        sizes = [int(h) for h in hidden or []]
    except (TypeError, ValueError):
        raise HopperError(f"agent.hidden must list positive layer sizes, got {hidden}") from None
    _require(all(h >= 1 for h in sizes), f"agent.hidden must list positive layer sizes, got {sizes}")
    _one_of(cfg, "agent.dueling_form", DUELING_FORMS, optional=True)
    per_levels = _get(cfg, "agent.layers_per_levels")
    positive_int = not isinstance(per_levels, bool) and isinstance(per_levels, int) and per_levels >= 1
    _require(per_levels is None or positive_int,
             f"agent.layers_per_levels must be a positive integer or null, got {per_levels!r}")
    agent = cfg.agent
    for key, names in [("agent.optimizer", OPTIMIZER_NAMES), ("agent.activation", ACTIVATION_NAMES)]:
        _require(_get(cfg, key) in names, f"{key} must be one of {list(names)}, got {_get(cfg, key)!r}")
    reduction = agent.get("loss_reduction", "mean")
    _require(reduction in LOSS_REDUCTIONS, f"agent.loss_reduction must be one of {list(LOSS_REDUCTIONS)}, "
                                           f"got {reduction!r}")
    if agent.get("table", False):
        _require(_get(cfg, "env.observation") == "index", "agent.table needs env.observation=index")
    elif agent.get("dueling", False):
        _require(bool(sizes), "agent.hidden must list at least one layer size for a dueling head")
    octaves = agent.get("fourier_octaves", 0)
    _require(not isinstance(octaves, bool) and isinstance(octaves, int) and octaves >= 0,
             f"agent.fourier_octaves must be a non-negative integer, got {octaves!r}")
    _require(not (octaves and agent.get("table", False)),
             "agent.fourier_octaves encodes a network's input; a Q table has none (set it to 0)")
    _one_of(cfg, "agent.weight_init", WEIGHT_INITS, optional=True)
    _require(not (_get(cfg, "agent.weight_init") == "tutorial" and agent.get("table", False)),
             "agent.weight_init=tutorial is for networks; a Q table starts at agent.table_init")
    if agent.get("learning_reward"):
        _typed("agent.learning_reward", agent.learning_reward, LearningReward)
        scale = _number(cfg, "agent.learning_reward.move_scale")
        cost = _number(cfg, "agent.learning_reward.step_cost")
        _number(cfg, "agent.learning_reward.goal")
        _number(cfg, "agent.learning_reward.hazard")
        _require(scale > 0 and cost >= 0,
                 f"agent.learning_reward: move_scale must be > 0 and step_cost >= 0, got {scale}, {cost}")


# -- replay (conf/replay/*.yaml) --------------------------------------------------------------------

@dataclass
class StorageNode:
    _target_: str = MISSING
    max_size: int = MISSING


@dataclass
class RandomSamplerNode:
    _target_: str = MISSING


@dataclass
class PrioritizedSamplerNode:
    _target_: str = MISSING
    max_capacity: int = MISSING
    alpha: float = MISSING
    beta: float = MISSING
    eps: float = MISSING
    reduction: str = MISSING


@dataclass
class ReplayBufferNode:
    _target_: str = MISSING
    priority_key: str = MISSING


@dataclass
class UniformTorchRL:
    storage: StorageNode = field(default_factory=StorageNode)
    sampler: RandomSamplerNode = field(default_factory=RandomSamplerNode)
    replay_buffer: ReplayBufferNode = field(default_factory=ReplayBufferNode)


@dataclass
class PrioritizedTorchRL:
    storage: StorageNode = field(default_factory=StorageNode)
    sampler: PrioritizedSamplerNode = field(default_factory=PrioritizedSamplerNode)
    replay_buffer: ReplayBufferNode = field(default_factory=ReplayBufferNode)


@dataclass
class UniformReplay:  # replay=uniform
    kind: str = MISSING
    size: int = MISSING
    torchrl: UniformTorchRL = field(default_factory=UniformTorchRL)


@dataclass
class Samplers:  # replay.sampling picks one
    independent: str = MISSING
    segments: str = MISSING


@dataclass
class PrioritizedReplay:  # replay=prioritized
    kind: str = MISSING
    size: int = MISSING
    alpha: float = MISSING
    beta: float = MISSING
    beta_end: float = MISSING
    beta_anneal_frames: int | None = MISSING
    eps: float = MISSING
    priority_clip: float | None = MISSING  # cap on |TD error| + eps (the tutorial's abs_err_upper)
    beta_increment: float | None = MISSING  # β + this per minibatch, up to beta_end
    new_priority: str = MISSING  # seen | tree
    sampling: str = MISSING
    samplers: Samplers = field(default_factory=Samplers)
    torchrl: PrioritizedTorchRL = field(default_factory=PrioritizedTorchRL)


def check_replay(cfg: DictConfig) -> None:
    size, batch = _integer(cfg, "replay.size"), _integer(cfg, "agent.batch_size")
    _require(size >= 1, f"replay.size must be >= 1, got {size}")
    _require(batch <= size, f"agent.batch_size ({batch}) is larger than the replay memory ({size})")
    _one_of(cfg, "replay.kind", REPLAY_KINDS)
    sampling = _get(cfg, "replay.sampling")
    _one_of(cfg, "replay.sampling", SAMPLINGS, optional=True)
    _require(sampling != "segments" or _get(cfg, "replay.kind") == "prioritized",
             "replay.sampling=segments needs replay=prioritized (segments of the total priority)")
    if _get(cfg, "replay.kind") != "prioritized":  # e.g. +replay.priority_clip=1 on a uniform memory
        for key, default in PER_READINGS.items():
            _require(_get(cfg, key) in (None, default), f"{key}={_get(cfg, key)} needs replay=prioritized")
    if _get(cfg, "replay.kind") == "prioritized":
        alpha, beta = _number(cfg, "replay.alpha"), _number(cfg, "replay.beta")
        _require(0 <= alpha <= 1 and beta >= 0,
                 f"replay.alpha must be in [0, 1] and replay.beta >= 0, got {alpha}, {beta}")
        for key in ("replay.priority_clip", "replay.beta_increment"):  # the DQN tutorial's PER readings
            _require(_get(cfg, key) is None or _number(cfg, key) > 0,
                     f"{key} must be > 0 or null, got {_get(cfg, key)}")
        _one_of(cfg, "replay.new_priority", NEW_PRIORITIES, optional=True)


# -- the TorchRL nodes (agent.torchrl, replay.torchrl) -----------------------------------------------

def check_nodes(cfg: DictConfig) -> None:
    """The TorchRL nodes are there and resolve (their values are interpolations of keys checked
    above). Their fields are checked against TorchRL's own schema when the part is built: that
    schema lives in TorchRL, which this module does not import."""
    for key in TORCHRL_NODES:
        node = _get(cfg, key)
        if not isinstance(node, DictConfig):
            raise HopperError(f"{key} is missing: the config names no TorchRL nodes to build from")
        try:
            OmegaConf.to_container(node, resolve=True)
        except OmegaConfBaseException as exc:
            raise HopperError(f"{key}: {str(exc).splitlines()[0]}") from None


@dataclass
class RunConfig:
    """The primary config of ``hopper_rl.run`` and ``hopper_rl.plan`` (conf/config.yaml's defaults
    list names it first), so that a top-level key it lacks (``sed=1``) or a scalar of the wrong type
    (``seed=x``, ``progress=maybe``) fails while composing, as in the groups. Its fields are in
    the order the config composed to before it was typed (``.hydra/config.yaml`` reads the same).
    ``terrain``, ``replay`` and ``agent`` are typed by the option chosen (six terrain schemas, two
    replay ones: no one type here), which names its own schema, so ``Any`` here swallows nothing
    (tests/test_config_schema.py checks that every group node composes onto a dataclass)."""

    env: Env = MISSING
    collector: Collector = MISSING
    eval: Eval = MISSING
    record: Record = MISSING
    checkpoint: Any = MISSING  # the run's Checkpoint settings; a path in evaluate and closed_loop
    seed: int = MISSING
    threads: int = MISSING  # torch threads
    resume: bool = MISSING
    progress: bool = MISSING
    terrain: Any = MISSING
    replay: Any = MISSING
    agent: Any = MISSING


@dataclass
class EvaluateConfig(RunConfig):  # conf/evaluate.yaml
    recording: str | None = MISSING
    slip: float | None = MISSING
    slip_episodes: int = MISSING


@dataclass
class Truth:  # closed_loop.yaml's true ground
    percent: float = MISSING
    seed: int = MISSING
    path: str | None = MISSING


@dataclass
class ClosedLoopConfig(RunConfig):  # conf/closed_loop.yaml
    sense_radius: float = MISSING
    episodes: int = MISSING
    truth: Truth = MISSING
    recording: str | None = MISSING


@dataclass
class Sites:
    bodies: Any = MISSING  # `all` or a list of names
    lat_step: float = MISSING
    lon_step: float = MISSING
    min_steps: int = MISSING


@dataclass
class SitesConfig(RunConfig):  # conf/sites.yaml
    sites: Sites = MISSING


@dataclass
class PlannerArch:
    arch: str = MISSING
    hidden: int = MISSING
    dilations: list[int] | None = MISSING


@dataclass
class TerrainDistribution:  # hopper_rl.terrain.distribution.Distribution's arguments
    min_side: int = MISSING
    max_side: int = MISSING
    families: list[str] = MISSING
    perturb_probability: float = MISSING
    perturb_max_percent: float = MISSING
    min_distance: int = MISSING
    seed: int = MISSING


@dataclass
class PretrainTrain:
    steps: int = MISSING
    batch_size: int = MISSING
    new_maps_per_step: int = MISSING
    memory: int = MISSING
    lr: float = MISSING
    value_noise: list[float] = MISSING
    reward_jitter: bool = MISSING
    max_seconds: float = MISSING
    eval_every: int = MISSING
    eval_maps: int = MISSING


@dataclass
class PretrainTestSet:
    count: int = MISSING
    height: int | None = MISSING
    width: int | None = MISSING


@dataclass
class PretrainConfig(RunConfig):  # conf/pretrain.yaml
    planner: PlannerArch = MISSING
    terrains: TerrainDistribution = MISSING
    train: PretrainTrain = MISSING
    test_sets: dict[str, PretrainTestSet] = MISSING


@dataclass
class Search:  # conf/search.yaml: one trial's seeds x maps (hopper_rl/search.py)
    exps: list[str] = MISSING
    generated: list[int] = MISSING  # +exp=generated terrain.index=i
    seeds: int = MISSING
    first_seed: int = MISSING
    frames: int = MISSING
    objective: str = MISSING
    width: int | None = MISSING


@dataclass
class SearchConfig(RunConfig):  # conf/search.yaml
    search: Search = MISSING


TOP_SCALARS = ("seed", "threads", "resume", "progress")  # RunConfig's own values (the rest are blocks)


def check_top(cfg: DictConfig) -> None:
    """The top-level scalars' rules (their types are RunConfig's; a config built by hand is untyped)."""
    _integer(cfg, "seed")
    _require(isinstance(cfg.get("resume", False), bool), f"resume must be true or false, got {cfg.get('resume')!r}")


# -- the registry ------------------------------------------------------------------------------------

# (ConfigStore group, option) -> schema. A group's YAML option names its schema in its
# defaults list: conf/config.yaml `- hopper_schema@env: env`; conf/terrain/B.yaml
# `- /hopper_schema/terrain/surface@_here_`.
SCHEMAS: dict[tuple[str, str], type] = {
    (GROUP, "env"): Env,
    (GROUP, "collector"): Collector,
    (GROUP, "eval"): Eval,
    (GROUP, "record"): Record,
    (GROUP, "checkpoint"): Checkpoint,
    (f"{GROUP}/terrain", "surface"): SurfaceTerrain,
    (f"{GROUP}/terrain", "discrete"): DiscreteTerrain,
    (f"{GROUP}/terrain", "discrete_paper"): DiscretePaperTerrain,
    (f"{GROUP}/terrain", "body"): BodyTerrain,
    (f"{GROUP}/terrain", "file"): FileTerrain,
    (f"{GROUP}/terrain", "generated"): GeneratedTerrain,
    (f"{GROUP}/agent", "dqn"): DQNAgent,
    (f"{GROUP}/agent", "tabular"): TabularAgent,
    (f"{GROUP}/replay", "uniform"): UniformReplay,
    (f"{GROUP}/replay", "prioritized"): PrioritizedReplay,
    # the primary configs: conf/config.yaml `- hopper_schema/top@_here_: run`, and each entry point's
    # own file `- override hopper_schema/top@_here_: evaluate`
    (f"{GROUP}/top", "run"): RunConfig,
    (f"{GROUP}/top", "evaluate"): EvaluateConfig,
    (f"{GROUP}/top", "closed_loop"): ClosedLoopConfig,
    (f"{GROUP}/top", "sites"): SitesConfig,
    (f"{GROUP}/top", "pretrain"): PretrainConfig,
    (f"{GROUP}/top", "search"): SearchConfig,
}

# Each topic's checks, in the order a run reports them (the first failing one is the error).
CHECKS: tuple[Callable[[DictConfig], None], ...] = (
    check_collector, check_agent, check_replay, check_eval, check_checkpoint, check_env, check_record,
    check_top, check_nodes,
)


def register() -> None:
    """Store every schema in Hydra's ConfigStore (idempotent). Called on import, and Hydra imports
    this module before it composes (``hydra_plugins/hopper_schemas``)."""
    store = ConfigStore.instance()
    for (group, name), node in SCHEMAS.items():
        store.store(group=group, name=name, node=node, provider="hopper_rl")


def validate(cfg: DictConfig) -> None:
    """The checks types cannot make: ranges, choices, rules across keys; a :class:`HopperError`
    naming the key and the value on the first that fails."""
    for check in CHECKS:
        check(cfg)


def schema_fields(schema: type, prefix: str = "") -> list[tuple[str, str]]:
    """``[(dotted key, type name)]`` of a schema, nested schemas flattened (the docs' reference)."""
    out = []
    for f in fields(schema):
        key, inner = f"{prefix}{f.name}", _schema_of(f.type)
        if inner is None:
            out.append((key, type_name(f.type)))
            continue
        if inner is not f.type:  # schema | None: null or that mapping
            out.append((key, f"{inner.__name__} or null"))
        out += schema_fields(inner, key + ".")
    return out


def _schema_of(tp: Any) -> type | None:
    """The dataclass a field holds (itself, or in ``X | None``), else None."""
    if is_dataclass(tp):
        return tp
    args = [a for a in getattr(tp, "__args__", ()) if a is not type(None)]
    return args[0] if len(args) == 1 and type(None) in getattr(tp, "__args__", ()) and is_dataclass(args[0]) else None


def type_name(tp: Any) -> str:
    """``list[int] | None`` -> ``list[int] or null``."""
    if tp is Any:
        return "any"
    args = getattr(tp, "__args__", ())
    if type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return f"{type_name(rest[0])} or null"
    if getattr(tp, "__origin__", None) is list:
        return f"list[{type_name(args[0])}]"
    return getattr(tp, "__name__", str(tp))


# -- --help (conf/hydra/help/hopper.yaml) ------------------------------------------------------------

# The keys --help shows, most used first (the docs' Configuration page lists every key).
HELP_KEYS = ("seed", "terrain.start", "terrain.goal", "terrain.perturb.percent", "terrain.perturb.seed",
             "terrain.path", "agent.lr", "agent.gamma", "agent.batch_size", "agent.init", "replay.size",
             "env.num_envs", "env.off_map", "env.observation", "env.slip", "collector.total_frames",
             "eval.every_frames", "record.mode", "checkpoint.every_frames", "resume", "threads")
# conf/ folders that are not groups a user picks (agent.torchrl comes with every agent; hydra/ is Hydra's)
HIDDEN_GROUPS = ("hydra", "agent/torchrl")
ADDED_GROUPS = ("exp", "preset", "budget")  # chosen with +GROUP=OPTION: not in conf/config.yaml's defaults
RUN_KEYS = ("seed", "threads", "env", "collector", "eval", "record", "checkpoint", "resume", "progress",
            "terrain", "replay", "agent")  # conf/config.yaml's top level: an entry point's own keys are the rest


def help_groups() -> str:
    """Every config group under conf/ with its options (a deprecated alias marked)."""
    from pathlib import Path

    from hopper_rl.config import CONFIG_DIR, DEPRECATED_OPTIONS

    conf = Path(CONFIG_DIR)
    groups = sorted({p.parent.relative_to(conf).as_posix() for p in conf.rglob("*.yaml") if p.parent != conf})
    lines = []
    for group in groups:
        if group.split("/")[0] == "hydra" and group != "hydra/launcher" or group in HIDDEN_GROUPS:
            continue
        renamed = DEPRECATED_OPTIONS.get(group, {})
        options = [f"{o} (deprecated alias of {renamed[o]})" if o in renamed else o
                   for o in sorted(p.stem for p in (conf / group).glob("*.yaml"))]
        how = f"+{group}" if group in ADDED_GROUPS else group
        lines.append(f"{how}: {', '.join(options)}")
    return "\n".join(lines)


def _type_of(root: DictConfig, key: str) -> str:
    parent, _, leaf = key.rpartition(".")
    node = OmegaConf.select(root, parent) if parent else root
    schema = OmegaConf.get_type(node) if isinstance(node, DictConfig) else None
    if schema is not None and is_dataclass(schema):
        for f in fields(schema):
            if f.name == leaf:
                return type_name(f.type)
    value = OmegaConf.select(root, key)
    return type(value).__name__ if value is not None else "any"


def help_keys(_root_: DictConfig) -> str:
    """The most used keys with their type and the value the composed config gives them, then the
    entry point's own top-level keys."""
    def show(key: str) -> str:
        value = OmegaConf.select(_root_, key, throw_on_resolution_failure=False)
        shown = OmegaConf.to_container(value) if isinstance(value, DictConfig | ListConfig) else value
        text = json.dumps(shown) if shown is None or isinstance(shown, bool) else shown  # null, true: as typed
        return f"{key} ({_type_of(_root_, key)}: {text})"

    keys = [k for k in HELP_KEYS if OmegaConf.select(_root_, k, default="\0") != "\0"]
    lines = [show(k) for k in keys]
    def leaves(key: str) -> list[str]:
        node = OmegaConf.select(_root_, key)
        return [x for k in node.keys() for x in leaves(f"{key}.{k}")] if isinstance(node, DictConfig) else [key]

    # an entry point's own keys: those conf/config.yaml lacks, or holds as a block where it has a value
    # (hopper_rl.evaluate's checkpoint=PATH)
    own = [leaf for k in map(str, _root_.keys()) if k != "hydra" and
           (k not in RUN_KEYS or not isinstance(_root_[k], DictConfig) and k not in ("seed", "threads", "resume",
                                                                                   "progress"))
           for leaf in leaves(k)]
    if own:
        lines += ["", "This command's own keys:"] + [show(k) for k in own]
    return "\n".join(lines)


def register_help() -> None:
    for name, fn in (("hopper_help_groups", help_groups), ("hopper_help_keys", help_keys)):
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, fn)


register()
register_help()
