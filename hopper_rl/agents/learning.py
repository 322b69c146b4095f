"""What the agent learns from besides the environment's reward (agent=tabular): the learning reward
of every move, and the duplicate weights of a Q table's minibatch."""

from __future__ import annotations

from typing import Any

import torch

from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.env.rules import Rewards, transition_table


def learning_rewards(rewards: Rewards, agent: Any) -> Rewards | None:
    """``agent.learning_reward`` applied to the environment's ``rewards`` (None: the agent learns
    from the environment's own reward)."""
    spec = agent.get("learning_reward")
    if not spec:
        return None
    scale, cost = float(spec.move_scale), float(spec.step_cost)
    return Rewards(walk=scale * rewards.walk - cost, roll=scale * rewards.roll - cost, hop=scale * rewards.hop - cost,
                   goal=float(spec.goal), hazard=float(spec.hazard))


def learning_reward_table(env: HopperEnv, agent: Any) -> torch.Tensor | None:
    """The learning reward of every move, ``[cells, 4]`` (float32), or None when the agent learns
    from the environment's reward (no ``agent.learning_reward``, the paper's agents).

    ``agent.learning_reward`` turns each move's environment reward ``r`` into
    ``move_scale * r - step_cost``, and sets its own goal and hazard rewards. With γ = 1 and goal 0
    the value of a cell is minus its cost to go, the min-energy objective; the step cost breaks
    energy ties towards fewer steps and makes wandering worse than any route. The engine stores it
    in each transition's row, in place of the environment's reward, which the metrics keep.
    (TorchRL's ``RewardScaling`` is affine in the whole reward, goal bonus included, so it cannot
    express this.) Its settings are checked in :mod:`hopper_rl.train.inputs`."""
    learning = learning_rewards(env.rewards, agent)
    if learning is None:
        return None
    t = env.terrain
    # terrain=body's optional gravity scales the learning move rewards too (step cost included)
    return torch.as_tensor(transition_table(t.levels, t.goal, learning, env.off_map, cost_scale=t.cost_scale).reward,
                           dtype=torch.float32)


def duplicate_weights(move: torch.Tensor) -> torch.Tensor:
    """Duplicate weights for K agents' minibatches: ``move [K, B]`` (each row one agent's moves,
    ``cell * 4 + action`` on its map) -> weights ``[K, B]``, 1 / (copies of the move in that
    agent's own minibatch).

    With a Q table and a summed loss, k copies of one entry would move it k times as far; these
    weights make every entry move by the mean of its targets, so one learning rate is stable on
    any map size. The engine multiplies them into any PER importance weights."""
    span = int(move.max()) + 1
    key = move + torch.arange(move.shape[0]).unsqueeze(1) * span  # agent k's moves never meet agent j's
    _, inverse, counts = torch.unique(key, return_inverse=True, return_counts=True)
    return 1.0 / counts[inverse].float()
