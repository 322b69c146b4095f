"""Construction in one place: ``build(cfg, inputs) -> Parts``, every TorchRL part of one run.

The parts are the ones the README names: the batched ``HopperEnv``; an ε-greedy ``QValueActor``
(``EGreedyModule``) run by a ``Collector``; a ``TensorDictReplayBuffer`` over a
``LazyTensorStorage`` with a ``RandomSampler`` or ``PrioritizedSampler`` (C++ sum tree); ``DQNLoss``
(as :class:`PlainDQNLoss`, its fast forward) with ``HardUpdate``; the optimiser. The replay memory,
loss, target updater and optimiser are built from TorchRL's own Hydra nodes (``replay.torchrl``,
``agent.torchrl``: :mod:`hopper_rl.agents.nodes`). Settings were checked once, before torch was
imported (:mod:`hopper_rl.train.inputs`); nothing here re-checks them.

The collector is built separately (:func:`make_collector`), after a resumed run has put its rovers
back: building it resets the environment, and a resumed run's reset must return them where they
were.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import TensorDictReplayBuffer
from torchrl.modules import EGreedyModule
from torchrl.objectives import DQNLoss, HardUpdate

from hopper_rl.agents import (
    TargetValues,
    is_prioritized,
    learning_reward_postproc,
    make_actor,
    make_loss,
    make_optimizer,
    make_qnet,
    make_replay,
    replay_keys,
)
from hopper_rl.agents.networks import count_height_levels
from hopper_rl.env import make_env
from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.train.inputs import Inputs


@dataclass
class Parts:
    """What one run is made of; the loop's mutable counters live in :class:`~hopper_rl.train.state.RunState`."""

    env: HopperEnv
    qnet: torch.nn.Module
    explore: EGreedyModule
    policy: TensorDictSequential
    loss: DQNLoss
    target_updater: HardUpdate
    optim: torch.optim.Optimizer
    target_values: TargetValues  # TD targets of collected frames: the accumulated Qtarget
    buffer: TensorDictReplayBuffer
    prioritized: bool
    keys: list  # what the replay memory stores of each frame
    postproc: Callable[[TensorDictBase], TensorDictBase] | None
    reward_key: str
    frames_per_batch: int
    obs_dim: int


def build(cfg: DictConfig, inputs: Inputs) -> Parts:
    agent, seed = cfg.agent, int(cfg.seed)
    env = make_env(cfg.env, inputs.terrain, seed=seed)
    obs_dim = env.observations.shape[1]
    postproc, reward_key = learning_reward_postproc(env, agent)
    qnet = make_qnet(agent, obs_dim, inputs.terrain.levels.size,
                     height_levels=count_height_levels(inputs.terrain.levels))  # agent.layers_per_levels
    warm_target = None
    if agent.get("init"):  # agent.init=PATH | pretrained: warm start (before the loss copies the target net)
        from hopper_rl.agents.warm_start import warm_start

        warm_target = copy.deepcopy(qnet)
        warm_start(qnet, agent.init, inputs.terrain, agent, cfg.env, target=warm_target)
    actor = make_actor(qnet, env.action_spec_unbatched)
    explore = EGreedyModule(env.action_spec, eps_init=float(agent.eps_init), eps_end=float(agent.eps_end),
                            annealing_num_steps=int(agent.eps_anneal_steps))
    loss, target_updater = make_loss(agent, actor, qnet)
    if warm_target is not None:
        # the loss copied the loaded Q net as its target; the checkpoint's own target replaces it
        # (the plain target net's tensors are the loss's target parameters: an in-place load)
        loss.nets.target.load_state_dict(warm_target.state_dict())
    loss.set_keys(reward=reward_key)
    buffer = make_replay(cfg.replay, int(agent.batch_size), seed=seed)
    return Parts(
        env=env, qnet=qnet, explore=explore, policy=TensorDictSequential(actor, explore), loss=loss,
        target_updater=target_updater, optim=make_optimizer(agent, loss),
        target_values=TargetValues(loss, qnet, float(agent.gamma)), buffer=buffer,
        prioritized=is_prioritized(buffer), keys=replay_keys(reward_key, bool(agent.get("dedup_weights", False))),
        postproc=postproc, reward_key=reward_key,
        frames_per_batch=env.batch_size[0] * int(cfg.collector.steps_per_batch), obs_dim=obs_dim,
    )


def make_collector(parts: Parts, frames: int, rovers: dict | None = None) -> Collector:
    """TorchRL's collector over ``frames`` more frames. ``rovers`` (a resumed run's
    ``{"state", "steps"}``) makes its first reset put every rover back where it was, so the
    observation it feeds the policy next is the one the interrupted run would have fed.

    Options chosen for speed, none changing what is collected: no trajectory ids (nothing reads
    them; 16 % of a one-rover frame), ``return_same_td`` (each batch is copied into the replay
    memory and read before the next one is collected)."""
    collector = Collector(parts.env, parts.policy, postproc=parts.postproc, frames_per_batch=parts.frames_per_batch,
                          total_frames=frames, auto_register_policy_transforms=False, track_traj_ids=False,
                          return_same_td=True)
    if rovers is not None:
        collector.reset(restore=rovers)
    return collector
