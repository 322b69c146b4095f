"""The DQN family's loss (Eq. 9-13), target-network copies and optimiser, from TorchRL parts."""

from __future__ import annotations

import copy
from typing import Any

import torch
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, ValueEstimators

from hopper_rl.errors import HopperError

OPTIMIZERS = {"rmsprop": torch.optim.RMSprop, "adam": torch.optim.Adam, "sgd": torch.optim.SGD}


def make_loss(agent: Any, actor: QValueActor) -> tuple[DQNLoss, HardUpdate]:
    """``DQNLoss`` (Double DQN per ``agent.double``) and a ``HardUpdate`` that copies the
    evaluation net into the target net after every ``agent.target_update_interval`` learning
    steps (torchrl 0.15 copies on calls K, 2K, ...; ``tests/test_agents.py`` checks it)."""
    gamma = float(agent.gamma)
    if not 0 < gamma <= 1:
        raise HopperError(f"agent.gamma must be in (0, 1], got {gamma}")
    interval = int(agent.target_update_interval)
    if interval < 1:
        raise HopperError(f"agent.target_update_interval must be >= 1, got {interval}")
    reduction = str(agent.get("loss_reduction", "mean"))
    if reduction not in ("mean", "sum"):
        raise HopperError(f"agent.loss_reduction must be 'mean' or 'sum', got {reduction!r}")
    loss = DQNLoss(actor, loss_function=str(agent.loss), delay_value=True, double_dqn=bool(agent.double),
                   reduction=reduction)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss, HardUpdate(loss, value_network_update_interval=interval)


def make_optimizer(agent: Any, loss: DQNLoss) -> torch.optim.Optimizer:
    lr = float(agent.lr)
    if not lr > 0:
        raise HopperError(f"agent.lr must be positive, got {lr}")
    if agent.optimizer not in OPTIMIZERS:
        raise HopperError(f"agent.optimizer must be one of {sorted(OPTIMIZERS)}, got {agent.optimizer!r}")
    return OPTIMIZERS[agent.optimizer](loss.parameters(), lr=lr)


class TargetValues:
    """TD targets ``y = r + γ (1 - terminated) Q_target(s', a*)`` of collected transitions, with
    ``a*`` the target net's argmax (or the evaluation net's, for Double DQN), as ``DQNLoss``
    computes them. Summed over an episode this is the paper's "accumulated Qtarget".

    Why not call the loss's value estimator: swapping the target parameters into the network
    (``to_module``) for every collected frame cost 18 % of a one-rover run. A plain copy of the
    target net, refreshed whenever ``HardUpdate`` copies (:meth:`sync`), costs one small forward.
    """

    def __init__(self, loss: DQNLoss, qnet: torch.nn.Module, gamma: float) -> None:
        self.loss, self.qnet, self.gamma = loss, qnet, gamma
        self.target = copy.deepcopy(qnet).requires_grad_(False)
        self.sync()

    @torch.no_grad()
    def sync(self) -> None:
        with self.loss.target_value_network_params.to_module(self.loss.value_network):
            state = {k: v.clone() for k, v in self.qnet.state_dict().items()}
        self.target.load_state_dict(state)

    @torch.no_grad()
    def __call__(self, reward: torch.Tensor, next_obs: torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
        q_next = self.target(next_obs)
        chooser = self.qnet(next_obs) if self.loss.double_dqn else q_next
        best = q_next.gather(-1, chooser.argmax(-1, keepdim=True)).squeeze(-1)
        return reward + self.gamma * (~terminated).float() * best
