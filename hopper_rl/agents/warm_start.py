"""``agent.init=PATH``: start an agent's Q network from a pre-trained one instead of from scratch.

- A planner checkpoint (``python -m hopper_rl.pretrain``, or ``pretrained`` for the committed
  ``checkpoints/pretrained.pt``) into a Q table (``agent.table``, e.g. ``agent=fast``): the planner
  plans on the run's map with the rewards the agent learns from (``agent.learning_reward`` if set,
  else ``env.reward``), and its action values for every cell become the table. The table then starts
  at (or next to) the fixed point the agent's own updates seek, and learning goes on from there.
- A run's ``checkpoint.pt`` into the same network architecture: its Q weights are copied.

The training loop needs one call, right after it builds the Q network::

    if cfg.agent.get("init"):
        warm_start(qnet, cfg.agent.init, terrain, cfg.agent, cfg.env)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from hopper_rl.agents.learning import learning_rewards as agent_learning_rewards
from hopper_rl.agents.networks import QTable
from hopper_rl.agents.planner import is_planner_file, load_planner
from hopper_rl.env import make_rewards
from hopper_rl.env.observations import map_observation
from hopper_rl.env.rules import Rewards
from hopper_rl.errors import HopperError
from hopper_rl.terrain import Terrain

PRETRAINED = Path(__file__).resolve().parents[2] / "checkpoints" / "pretrained.pt"


def learning_rewards(agent: Any, env: Any) -> Rewards:
    """The rewards the agent's targets are built from (``agent.learning_reward`` or ``env.reward``)."""
    r = make_rewards(env.reward)
    return agent_learning_rewards(r, agent) or r


@torch.no_grad()
def warm_start(qnet: torch.nn.Module, init: str | Path, terrain: Terrain, agent: Any, env: Any) -> str:
    """Initialise ``qnet`` from ``init``; returns what was loaded. One-line errors on a mismatch."""
    path = PRETRAINED if str(init) == "pretrained" else Path(str(init))
    if is_planner_file(path):
        if not isinstance(qnet, QTable):
            raise HopperError("agent.init: a planner checkpoint initialises a Q table (agent.table=true, "
                              "env.observation=index, e.g. agent=fast)")
        if float(getattr(terrain, "cost_scale", 1.0) or 1.0) != 1.0:
            raise HopperError("agent.init: a planner checkpoint cannot warm-start a terrain with a cost scale")
        planner, _ = load_planner(path)
        planner.set_rewards(learning_rewards(agent, env), str(env.off_map))
        obs = torch.as_tensor(map_observation(terrain.levels, terrain.start, terrain.goal))
        q = planner.q_table(obs).to(qnet.q.dtype)
        if q.shape != qnet.q.shape:
            raise HopperError(f"agent.init: planner gave {tuple(q.shape)} values, "
                              f"the table holds {tuple(qnet.q.shape)}")
        qnet.q.copy_(q)
        return f"planner {path}"
    # (hopper_rl.train.checkpoint sits above this layer, so the run checkpoint is read here)
    if not path.is_file():
        raise HopperError(f"agent.init: checkpoint not found: {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 (torch raises many types for a corrupt file)
        raise HopperError(f"agent.init: {path}: not a readable checkpoint ({type(exc).__name__})") from None
    if not isinstance(ckpt, dict) or not isinstance(ckpt.get("qnet"), dict):
        raise HopperError(f"agent.init: {path}: neither a planner nor a run checkpoint")
    try:
        qnet.load_state_dict(ckpt["qnet"])
    except (RuntimeError, KeyError, TypeError) as exc:
        first = str(exc).split("\n")[0]
        raise HopperError(f"agent.init: {path} holds another network: {first}") from None
    return f"checkpoint {path}"
