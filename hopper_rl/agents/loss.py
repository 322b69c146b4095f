"""The DQN family's loss (Eq. 9-13), target-network copies and optimiser, from TorchRL parts.

:class:`PlainDQNLoss` is TorchRL's ``DQNLoss`` (same parameters, target parameters, keys, value
estimator settings, ``td_error`` output and ``HardUpdate``), with its ``forward`` computed on plain
modules. Why: ``DQNLoss.forward`` swaps the online and target parameters into the actor with
``to_module`` three times per call and runs the TensorDict actor; for the paper's 8-15-15-4 net
that was ~1.6 ms of a ~2 ms update on this machine (``benchmarks/results/pipeline_overhead.md``).
Here the target network is a plain copy of the Q network whose tensors *are* the loss's target
parameters (bound once), so ``HardUpdate``'s in-place copies reach it with no swap at all.
``tests/test_agents.py`` checks loss, gradients and ``td_error`` against ``DQNLoss.forward``.
"""

from __future__ import annotations

import copy
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, ValueEstimators
from torchrl.objectives.utils import distance_loss

from hopper_rl.agents.group import GroupDQNLoss, StackedQNet, StackedQTable
from hopper_rl.agents.nodes import build as build_node
from hopper_rl.agents.tf1_rmsprop import TF1RMSprop
from hopper_rl.errors import HopperError

# The optimisers agent.optimizer names (TorchRL's optimizer/rmsprop, adam, sgd nodes build them;
# rmsprop_tf1, TF1's RMSProp, ours on the fields of TorchRL's optimizer/rmsprop node).
OPTIMIZERS = {"rmsprop": torch.optim.RMSprop, "adam": torch.optim.Adam, "sgd": torch.optim.SGD,
              "rmsprop_tf1": TF1RMSprop}
OPTIMIZER_SCHEMAS = {"rmsprop_tf1": "rmsprop"}  # TorchRL has no node of its own for these


class _PlainNets:
    """The online and target Q networks as plain modules; not an ``nn.Module`` on purpose, so the
    loss does not register them (the optimiser takes ``loss.parameters()``)."""

    def __init__(self, online: nn.Module, target: nn.Module) -> None:
        self.online, self.target = online, target


class PlainDQNLoss(DQNLoss):
    """``DQNLoss`` whose forward runs the Q network and a bound target copy directly.

    Same result as ``DQNLoss.forward`` for a TD(0) estimator on a ``QValueActor`` over ``qnet``:
    ``y = r + γ (1 − terminated) Q_target(s', a*)`` (``a*`` from the target net, or the online one
    for Double DQN), loss ``distance(Q(s, a), y)`` reduced with the ``priority_weight`` key as
    TorchRL reduces it (weighted mean ``Σ w l / Σ w``, or ``Σ w l``), and ``(Q(s, a) − y)²`` written
    to the priority key."""

    def __init__(self, actor: QValueActor, qnet: nn.Module, gamma: float, **kwargs: Any) -> None:
        if not kwargs.setdefault("delay_value", True):  # its forward reads the bound target copy
            raise HopperError("agent.torchrl.loss.delay_value=false: PlainDQNLoss needs a target network")
        super().__init__(actor, **kwargs)
        self.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        self.gamma = float(gamma)
        # Bound by make_loss once HardUpdate is attached (reading the target parameters before
        # that makes TorchRL warn that no updater is associated with them).
        self.nets = _PlainNets(qnet, copy.deepcopy(qnet).requires_grad_(False))

    def bind_target(self) -> None:
        """Make the plain target net use the loss's target tensors (again after they are replaced,
        e.g. by ``load_state_dict``)."""
        target_actor = QValueActor(self.nets.target, in_keys=["observation"], spec=self.value_network.spec)
        self.target_value_network_params.to_module(target_actor)

    def load_target_state_dict(self, state: dict) -> None:
        self.target_value_network_params.load_state_dict(state)
        self.bind_target()

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        keys = self.tensor_keys
        nxt = tensordict.get("next")
        action = tensordict.get(keys.action)
        pred = self.nets.online(tensordict.get("observation")).gather(-1, action.unsqueeze(-1)).squeeze(-1)
        with torch.no_grad():
            next_obs = nxt.get("observation")
            q_next = self.nets.target(next_obs)
            chooser = self.nets.online(next_obs) if self.double_dqn else q_next
            best = q_next.gather(-1, chooser.argmax(-1, keepdim=True)).squeeze(-1)
            not_terminated = (~nxt.get(keys.terminated).squeeze(-1)).to(best.dtype)
            target = nxt.get(keys.reward).squeeze(-1) + self.gamma * not_terminated * best
            tensordict.set(keys.priority, (pred - target).pow(2).unsqueeze(-1), inplace=True)
        loss = distance_loss(pred, target, self.loss_function)
        weights = tensordict.get(keys.priority_weight, None)
        if weights is not None:
            weights = weights.reshape(loss.shape)
            loss = (loss * weights).sum() / weights.sum() if self.reduction == "mean" else (loss * weights).sum()
        else:
            loss = loss.mean() if self.reduction == "mean" else loss.sum()
        return TensorDict(loss=loss)


# DQNLossConfig's fields that name tensordict keys: set with ``set_keys`` (as TorchRL's own factory
# for its loss/dqn node does), not passed to ``DQNLoss.__init__``.
KEY_FIELDS = ("action_key", "action_value_key", "value_key", "reward_key", "done_key", "terminated_key",
              "priority_key", "priority_weight_key")


def dqn_loss(value_network: QValueActor, qnet: nn.Module | None = None, *, gamma: float | None,
             **fields: Any) -> DQNLoss:
    """The ``_target_`` of ``agent.torchrl.loss``: a ``DQNLoss`` from the fields of TorchRL's
    ``loss/dqn`` node (``DQNLossConfig``: loss_function, delay_value, double_dqn, reduction, the
    key fields, ...) and a TD(0) value estimator with discount ``gamma``.

    With ``qnet`` (the module inside ``value_network``) a :class:`PlainDQNLoss`, the fast path the
    training loop uses; without it, TorchRL's ``DQNLoss`` itself. Why not TorchRL's own target for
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
    else:
        loss = PlainDQNLoss(value_network, qnet, float(gamma), **fields)
    if keys:
        loss.set_keys(**keys)
    return loss


def _nodes(agent: Any) -> Any:
    return agent.get("torchrl") or {}


def make_loss(agent: Any, actor: QValueActor, qnet: nn.Module | None = None) -> tuple[DQNLoss, HardUpdate]:
    """``DQNLoss`` (Double DQN per ``agent.double``) and a ``HardUpdate`` that copies the
    evaluation net into the target net after every ``agent.target_update_interval`` learning
    steps (torchrl 0.15 copies on calls K, 2K, ...; ``tests/test_agents.py`` checks it), built from
    TorchRL's ``loss/dqn`` and ``target_net_updater/hard`` nodes in ``agent.torchrl``.

    With ``qnet`` (the module inside ``actor``) the loss is a :class:`PlainDQNLoss` (the fast path
    the training loop uses); without it, TorchRL's ``DQNLoss`` itself. Settings are checked once,
    in :mod:`hopper_rl.train.inputs` (before torch is imported)."""
    nodes = _nodes(agent)
    loss = build_node("loss", nodes.get("loss"), "agent.torchrl.loss", schema="dqn", value_network=actor, qnet=qnet)
    # TorchRL's node is partial (its loss_module comes from the loss node): bound here, then built
    updater = build_node("target_net_updater", nodes.get("target_net_updater"), "agent.torchrl.target_net_updater",
                         schema="hard", loss_module=loss)()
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
