"""The DQN family's loss (Eq. 9-13), target-network copies and optimiser, from TorchRL parts.

The engine's loss is :class:`~hopper_rl.agents.group.GroupDQNLoss` (TorchRL's ``DQNLoss`` for K
agents, over a stacked network); built here from TorchRL's ``loss/dqn`` node, with TorchRL's
``HardUpdate`` (or ``SoftUpdate``) and a ``torch.optim`` optimiser from its ``optimizer/*`` nodes. Without a stacked
network the same factories build TorchRL's own ``DQNLoss``: the single-agent reference the
tests hold the engine's loss to (``tests/test_vectorized.py``).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate, ValueEstimators

from hopper_rl.agents.group import GroupDQNLoss, StackedQNet, StackedQTable
from hopper_rl.agents.nodes import build as build_node
from hopper_rl.agents.tf1_rmsprop import TF1RMSprop
from hopper_rl.errors import HopperError

# The optimisers agent.optimizer names (TorchRL's optimizer/rmsprop, adam, sgd nodes build them;
# rmsprop_tf1, TF1's RMSProp, ours on the fields of TorchRL's optimizer/rmsprop node).
OPTIMIZERS = {"rmsprop": torch.optim.RMSprop, "adam": torch.optim.Adam, "sgd": torch.optim.SGD,
              "rmsprop_tf1": TF1RMSprop}
OPTIMIZER_SCHEMAS = {"rmsprop_tf1": "rmsprop"}  # TorchRL has no node of its own for these


# DQNLossConfig's fields that name tensordict keys: set with ``set_keys`` (as TorchRL's own factory
# for its loss/dqn node does), not passed to ``DQNLoss.__init__``.
KEY_FIELDS = ("action_key", "action_value_key", "value_key", "reward_key", "done_key", "terminated_key",
              "priority_key", "priority_weight_key")


def dqn_loss(value_network: QValueActor, qnet: nn.Module | None = None, *, gamma: float | None,
             **fields: Any) -> DQNLoss:
    """The ``_target_`` of ``agent.torchrl.loss``: a ``DQNLoss`` from the fields of TorchRL's
    ``loss/dqn`` node (``DQNLossConfig``: loss_function, delay_value, double_dqn, reduction, the
    key fields, ...) and a TD(0) value estimator with discount ``gamma``.

    With ``qnet`` (the stacked module inside ``value_network``) a :class:`GroupDQNLoss`, the
    engine's; without it, TorchRL's ``DQNLoss`` itself. Why not TorchRL's own target for
    the node: it builds ``DQNLoss`` only, whose forward swaps parameters three times per call."""
    if gamma is None:
        raise HopperError("agent.torchrl.loss.gamma is null: the DQN family's TD(0) target needs a discount")
    keys = {k.removesuffix("_key"): fields.pop(k) for k in KEY_FIELDS if fields.get(k) is not None}
    fields = {k: v for k, v in fields.items() if k not in KEY_FIELDS}
    if qnet is None:
        loss = DQNLoss(value_network, **fields)
        loss.make_value_estimator(ValueEstimators.TD0, gamma=float(gamma))
    elif isinstance(qnet, StackedQNet | StackedQTable):
        loss = GroupDQNLoss(value_network, qnet, float(gamma), **fields)
    else:  # one agent's plain network: TorchRL's DQNLoss (no qnet) or a group of one (stack_qnets)
        raise HopperError(f"dqn_loss takes a stacked network (hopper_rl.agents.group.stack_qnets), "
                          f"not {type(qnet).__name__}")
    if keys:
        loss.set_keys(**keys)
    return loss


def _nodes(agent: Any) -> Any:
    return agent.get("torchrl") or {}


def make_loss(agent: Any, actor: QValueActor, qnet: nn.Module | None = None
              ) -> tuple[DQNLoss, HardUpdate | SoftUpdate]:
    """``DQNLoss`` (Double DQN per ``agent.double``) and a ``HardUpdate`` that copies the
    evaluation net into the target net after every ``agent.target_update_interval`` learning
    steps (torchrl 0.15 copies on calls K, 2K, ...; ``tests/test_agents.py`` checks it), built from
    TorchRL's ``loss/dqn`` and ``target_net_updater/hard`` nodes in ``agent.torchrl``; with
    ``agent.target_tau`` set, a ``SoftUpdate`` (``target_net_updater/soft``) that moves the target
    ``tau`` of the way to the evaluation net on those steps instead.

    With ``qnet`` (the stacked module inside ``actor``) the loss is a :class:`GroupDQNLoss` (the
    engine's); without it, TorchRL's ``DQNLoss`` itself. Settings are checked once,
    in :mod:`hopper_rl.train.inputs` (before torch is imported)."""
    nodes = _nodes(agent)
    loss = build_node("loss", nodes.get("loss"), "agent.torchrl.loss", schema="dqn", value_network=actor, qnet=qnet)
    # TorchRL's node is partial (its loss_module comes from the loss node): bound here, then built
    if agent.get("target_tau") is None:
        updater = build_node("target_net_updater", nodes.get("target_net_updater"),
                             "agent.torchrl.target_net_updater", schema="hard", loss_module=loss)()
    else:  # the interval rides as an argument: TorchRL's soft node has no field for it
        updater = build_node("target_net_updater", nodes.get("soft_target_net_updater"),
                             "agent.torchrl.soft_target_net_updater", schema="soft", loss_module=loss)(
            value_network_update_interval=int(agent.target_update_interval))
    if qnet is not None:
        loss.bind_target()
    return loss, updater


def make_optimizer(agent: Any, loss: DQNLoss) -> torch.optim.Optimizer:
    """The optimiser TorchRL's ``optimizer/<agent.optimizer>`` node builds (``agent.torchrl.optimizer``),
    over the loss's parameters."""
    if agent.optimizer not in OPTIMIZERS:  # the one check a direct caller (tests, benchmarks) can hit
        raise HopperError(f"agent.optimizer must be one of {sorted(OPTIMIZERS)}, got {agent.optimizer!r}")
    name = str(agent.optimizer)
    node = (_nodes(agent).get("optimizer") or {}).get(name)
    optimizer = build_node("optimizer", node, f"agent.torchrl.optimizer.{name}",
                           schema=OPTIMIZER_SCHEMAS.get(name))(loss.parameters())
    if not isinstance(optimizer, OPTIMIZERS[name]):  # the node's _target_ set by hand to another class
        built = type(optimizer).__name__
        raise HopperError(f"agent.optimizer={name} but agent.torchrl.optimizer.{name} builds {built}")
    return optimizer


def discounts(gamma: float, terminal: torch.Tensor, terminal_mask: bool = True) -> torch.Tensor:
    """The discount of each move in the TD target ``r + discount * Q_target(s', a*)``:
    ``γ (1 - terminal)`` (``agent.terminal_mask=true``, DQN's and TorchRL's), or ``γ`` on every move,
    terminal ones included (``false``: Eqs. 10-13 as printed and the DQN tutorial's code, which
    stores no done flag: ``experiments/screens/tutorial.md``); ``terminal`` is a bool tensor."""
    if not terminal_mask:
        return torch.full(terminal.shape, float(gamma))
    return float(gamma) * (1.0 - terminal.float())
