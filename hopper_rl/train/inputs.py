"""Everything a run needs checked before it starts, without torch: settings, terrain, oracle.

Kept torch-free on purpose: ``python -m hopper_rl.run`` calls :func:`prepare` before importing
torch and TorchRL (4-5 s of imports on a small machine), so a bad map or a typo in a setting is
reported in well under a second, and nothing has been written to the run directory yet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from hopper_rl.config import TORCHRL_NODES
from hopper_rl.env import make_rewards
from hopper_rl.env.observations import OBSERVATIONS
from hopper_rl.env.rules import OFF_MAP_MODES, Rewards
from hopper_rl.errors import HopperError
from hopper_rl.oracle import Plan, solve
from hopper_rl.record import MODES as RECORD_MODES
from hopper_rl.terrain import Terrain, make_terrain

# Names the factories accept, spelled here because those modules import torch
# (tests/test_run.py checks that they agree).
START_MODES = ("fixed", "random")  # hopper_env.START_MODES
REPLAY_KINDS = ("uniform", "prioritized")  # agents.replay.make_replay
STOP_RULES = ("stable", "fixed_point")  # eval.stop_rule, read by hopper_rl.train.engine
OPTIMIZER_NAMES = ("adam", "rmsprop", "rmsprop_tf1", "sgd")  # agents.loss.OPTIMIZERS
ACTIVATION_NAMES = ("elu", "relu", "tanh")  # agents.networks.ACTIVATIONS
LOSS_REDUCTIONS = ("mean", "sum")
DUELING_FORMS = ("mean", "paper")  # agents.networks.DUELING_FORMS, which would import torch
SAMPLINGS = ("independent", "segments")  # agents.segment_sampler.SAMPLINGS, which would import torch
EPS_ANNEAL_PER = ("update", "frame")  # agent.eps_anneal_per, read by train.engine
WEIGHT_INITS = ("torch", "tutorial")  # agents.networks.WEIGHT_INITS
NEW_PRIORITIES = ("seen", "tree")  # agents.batched.NEW_PRIORITIES
# The PER readings of the DQN tutorial (experiments/screens/tutorial.md) with their defaults: other
# values need replay=prioritized.
PER_READINGS = {"replay.priority_clip": None, "replay.beta_increment": None, "replay.new_priority": "seen"}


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


def validate(cfg: DictConfig) -> None:
    """Settings that would otherwise fail deep inside TorchRL, or silently mean nonsense.

    Every message names the key and the value, so the one-line error says what to change."""
    total = _integer(cfg, "collector.total_frames")
    eps_init, eps_end = _number(cfg, "agent.eps_init"), _number(cfg, "agent.eps_end")
    gamma, lr = _number(cfg, "agent.gamma"), _number(cfg, "agent.lr")
    batch, size = _integer(cfg, "agent.batch_size"), _integer(cfg, "replay.size")
    value_tol = _get(cfg, "eval.value_tol")
    checks = [
        (total > 0, f"collector.total_frames must be > 0, got {total}"),
        (_integer(cfg, "collector.steps_per_batch") > 0, "collector.steps_per_batch must be > 0"),
        (0 <= eps_init <= 1, f"agent.eps_init must be in [0, 1], got {eps_init}"),
        (0 <= eps_end <= 1, f"agent.eps_end must be in [0, 1], got {eps_end}"),
        (_integer(cfg, "agent.eps_anneal_steps") >= 1, "agent.eps_anneal_steps must be >= 1"),
        (_integer(cfg, "agent.updates_per_batch") >= 0, "agent.updates_per_batch must be >= 0"),
        (_integer(cfg, "agent.learning_starts") >= 0, "agent.learning_starts must be >= 0"),
        (_get(cfg, "agent.learn_every") is None or _integer(cfg, "agent.learn_every") >= 1,
         f"agent.learn_every must be >= 1, got {_get(cfg, 'agent.learn_every')}"),
        (_get(cfg, "agent.eps_anneal_per") in (None, *EPS_ANNEAL_PER),
         f"agent.eps_anneal_per must be one of {EPS_ANNEAL_PER}, got {_get(cfg, 'agent.eps_anneal_per')!r}"),
        (_integer(cfg, "agent.target_update_interval") >= 1, "agent.target_update_interval must be >= 1"),
        (0 < gamma <= 1, f"agent.gamma must be in (0, 1], got {gamma}"),
        (lr > 0, f"agent.lr must be positive, got {lr}"),
        (size >= 1, f"replay.size must be >= 1, got {size}"),
        (batch >= 1, f"agent.batch_size must be >= 1, got {batch}"),
        (batch <= size, f"agent.batch_size ({batch}) is larger than the replay memory ({size})"),
        (_integer(cfg, "eval.every_frames") > 0, "eval.every_frames must be > 0"),
        (_integer(cfg, "eval.stop_when_stable") >= 0, "eval.stop_when_stable must be >= 0"),
        (value_tol is None or _number(cfg, "eval.value_tol") >= 0, "eval.value_tol must be >= 0 or null"),
        (_get(cfg, "eval.stop_rule") in STOP_RULES,
         f"eval.stop_rule must be one of {STOP_RULES}, got {_get(cfg, 'eval.stop_rule')!r}"),
        (_get(cfg, "eval.stop_rule") != "fixed_point" or value_tol is not None,
         "eval.stop_rule=fixed_point needs eval.value_tol (the Bellman residual it accepts)"),
        (_get(cfg, "eval.max_steps") is None or _integer(cfg, "eval.max_steps") >= 0,
         f"eval.max_steps must be >= 0 or null, got {_get(cfg, 'eval.max_steps')}"),
        (_integer(cfg, "checkpoint.every_frames") >= 0,
         f"checkpoint.every_frames must be >= 0 (0: only at the end), got {_get(cfg, 'checkpoint.every_frames')}"),
        (_integer(cfg, "env.num_envs") >= 1, f"env.num_envs must be >= 1, got {_get(cfg, 'env.num_envs')}"),
        (_integer(cfg, "env.max_steps") >= 1, f"env.max_steps must be >= 1, got {_get(cfg, 'env.max_steps')}"),
        (_get(cfg, "env.off_map") in OFF_MAP_MODES,
         f"env.off_map must be one of {OFF_MAP_MODES}, got {_get(cfg, 'env.off_map')!r}"),
        (_get(cfg, "env.observation") in OBSERVATIONS,
         f"env.observation must be one of {OBSERVATIONS}, got {_get(cfg, 'env.observation')!r}"),
        (_get(cfg, "env.start_mode") in START_MODES,
         f"env.start_mode must be one of {START_MODES}, got {_get(cfg, 'env.start_mode')!r}"),
        (_get(cfg, "env.slip") is None or 0 <= _number(cfg, "env.slip") < 1,
         f"env.slip must be in [0, 1), got {_get(cfg, 'env.slip')}"),
        (_get(cfg, "replay.kind") in REPLAY_KINDS,
         f"replay.kind must be one of {REPLAY_KINDS}, got {_get(cfg, 'replay.kind')!r}"),
        (str(_get(cfg, "record.mode")).lower() in RECORD_MODES,
         f"record.mode must be one of {', '.join(RECORD_MODES)}; got {_get(cfg, 'record.mode')!r}"),
        (isinstance(cfg.get("resume", False), bool), f"resume must be true or false, got {cfg.get('resume')!r}"),
    ]
    _integer(cfg, "seed")
    hidden = _get(cfg, "agent.hidden")
    try:
        sizes = [int(h) for h in hidden or []]
    except (TypeError, ValueError):
        raise HopperError(f"agent.hidden must list positive layer sizes, got {hidden}") from None
    if any(h < 1 for h in sizes):
        raise HopperError(f"agent.hidden must list positive layer sizes, got {sizes}")
    for ok, message in checks:
        if not ok:
            raise HopperError(message)
    form = _get(cfg, "agent.dueling_form")
    if form is not None and form not in DUELING_FORMS:
        raise HopperError(f"agent.dueling_form must be one of {DUELING_FORMS}, got {form!r}")
    sampling = _get(cfg, "replay.sampling")
    if sampling is not None and sampling not in SAMPLINGS:
        raise HopperError(f"replay.sampling must be one of {SAMPLINGS}, got {sampling!r}")
    if sampling == "segments" and _get(cfg, "replay.kind") != "prioritized":
        raise HopperError("replay.sampling=segments needs replay=prioritized (segments of the total priority)")
    per_levels = _get(cfg, "agent.layers_per_levels")
    if per_levels is not None and (isinstance(per_levels, bool) or not isinstance(per_levels, int) or per_levels < 1):
        raise HopperError(f"agent.layers_per_levels must be a positive integer or null, got {per_levels!r}")
    if _get(cfg, "replay.kind") == "prioritized":
        alpha, beta = _number(cfg, "replay.alpha"), _number(cfg, "replay.beta")
        if not 0 <= alpha <= 1 or beta < 0:
            raise HopperError(f"replay.alpha must be in [0, 1] and replay.beta >= 0, got {alpha}, {beta}")
    validate_agent(cfg, sizes)
    validate_tutorial(cfg)
    validate_nodes(cfg)


def validate_tutorial(cfg: DictConfig) -> None:
    """The DQN tutorial's readings (``agent.weight_init``, ``agent.terminal_mask``,
    ``replay.priority_clip``, ``replay.beta_increment``, ``replay.new_priority``)."""
    init = _get(cfg, "agent.weight_init")
    if init is not None and init not in WEIGHT_INITS:
        raise HopperError(f"agent.weight_init must be one of {WEIGHT_INITS}, got {init!r}")
    if init == "tutorial" and _get(cfg, "agent.table"):
        raise HopperError("agent.weight_init=tutorial is for networks; a Q table starts at agent.table_init")
    mask = _get(cfg, "agent.terminal_mask")
    if mask is not None and not isinstance(mask, bool):
        raise HopperError(f"agent.terminal_mask must be true or false, got {mask!r}")
    per = {key: _get(cfg, key) for key in ("replay.priority_clip", "replay.beta_increment", "replay.new_priority")}
    if _get(cfg, "replay.kind") != "prioritized":
        for key, value in per.items():
            if value is not None and value != PER_READINGS[key]:
                raise HopperError(f"{key}={value} needs replay=prioritized")
        return
    for key in ("replay.priority_clip", "replay.beta_increment"):
        if per[key] is not None and not _number(cfg, key) > 0:
            raise HopperError(f"{key} must be > 0 or null, got {per[key]}")
    if per["replay.new_priority"] is not None and per["replay.new_priority"] not in NEW_PRIORITIES:
        raise HopperError(f"replay.new_priority must be one of {NEW_PRIORITIES}, got {per['replay.new_priority']!r}")


def validate_nodes(cfg: DictConfig) -> None:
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


def validate_agent(cfg: DictConfig, hidden: list[int]) -> None:
    """The agent's network, loss and learning-reward settings (the factories do not check them)."""
    agent = cfg.agent
    choices = [("agent.optimizer", OPTIMIZER_NAMES), ("agent.activation", ACTIVATION_NAMES),
               ("agent.loss_reduction", LOSS_REDUCTIONS)]
    for key, names in choices:
        value = _get(cfg, key) if key != "agent.loss_reduction" else agent.get("loss_reduction", "mean")
        if value not in names:
            raise HopperError(f"{key} must be one of {list(names)}, got {value!r}")
    if agent.get("table", False):
        if _get(cfg, "env.observation") != "index":
            raise HopperError("agent.table needs env.observation=index")
    elif agent.get("dueling", False) and not hidden:
        raise HopperError("agent.hidden must list at least one layer size for a dueling head")
    spec = agent.get("learning_reward")
    if spec:
        scale, cost = _number(cfg, "agent.learning_reward.move_scale"), _number(cfg, "agent.learning_reward.step_cost")
        _number(cfg, "agent.learning_reward.goal")
        _number(cfg, "agent.learning_reward.hazard")
        if scale <= 0 or cost < 0:
            raise HopperError(f"agent.learning_reward: move_scale must be > 0 and step_cost >= 0, got {scale}, {cost}")


@dataclass(frozen=True)
class Inputs:
    """A run's checked inputs: the terrain, the environment's rewards and the oracle's answer."""

    terrain: Terrain
    rewards: Rewards
    plan: Plan


def prepare(cfg: DictConfig) -> Inputs:
    """Validate the settings, build the terrain and solve it; raise :class:`HopperError` on bad input."""
    validate(cfg)
    terrain = make_terrain(cfg.terrain)
    rewards = make_rewards(cfg.env.reward)
    plan = solve(terrain, rewards, float(cfg.agent.gamma), str(cfg.env.off_map))
    if not plan.reachable:
        raise HopperError(f"goal {list(terrain.goal)} is unreachable from start {list(terrain.start)}")
    return Inputs(terrain, rewards, plan)
