"""Agents: Q networks, replay memories and the DQN family's loss, built from TorchRL parts.
Factories are named after their config groups: ``agent`` -> :func:`make_actor` / :func:`make_loss`,
``replay`` -> :func:`make_replay`; the replay memory, loss, target updater and optimiser come from
TorchRL's own Hydra nodes in ``replay.torchrl`` / ``agent.torchrl`` (:mod:`hopper_rl.agents.nodes`)."""

from hopper_rl.agents.loss import discounts, make_loss, make_optimizer
from hopper_rl.agents.networks import make_actor, make_qnet
from hopper_rl.agents.replay import anneal_beta, is_prioritized, make_replay

__all__ = ["anneal_beta", "discounts", "is_prioritized", "make_actor", "make_loss", "make_optimizer", "make_qnet",
           "make_replay"]
