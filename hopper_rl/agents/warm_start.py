"""``agent.init=PATH``: start an agent's Q network from a pre-trained one instead of from scratch.

- A planner checkpoint (``python -m hopper_rl.pretrain``, or ``pretrained`` for the committed
  ``checkpoints/pretrained.pt``) into a Q table (``agent.table``, e.g. ``agent=tabular``): the planner
  plans on the run's map with the rewards the agent learns from (``agent.learning_reward`` if set,
  else ``env.reward``), and its action values for every cell become the table. The table then starts
  at (or next to) the fixed point the agent's own updates seek, and learning goes on from there.
- A run's ``checkpoint.pt`` (either engine's) into the same network architecture: its Q weights
  are copied, and with ``target`` given its target network's weights too (the single-seed loop
  and the vectorised engine both pass one). Only the networks: the optimiser state, ε and the
  replay memory start fresh (``agent.eps_init`` etc. set the schedule). ``+agent.init_replay=true``
  (load the replay memory too) is refused with one line: a finished checkpoint holds no replay
  memory (the vectorised engine never saves one, the single-seed loop only in unfinished ones).

The training loop calls it right after it builds the Q network and its target::

    if cfg.agent.get("init"):
        warm_start(qnet, cfg.agent.init, terrain, cfg.agent, cfg.env, target=target_net)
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
from hopper_rl.safe_load import load_data_only
from hopper_rl.terrain import Terrain

PRETRAINED = Path(__file__).resolve().parents[2] / "checkpoints" / "pretrained.pt"


def learning_rewards(agent: Any, env: Any) -> Rewards:
    """The rewards the agent's targets are built from (``agent.learning_reward`` or ``env.reward``)."""
    r = make_rewards(env.reward)
    return agent_learning_rewards(r, agent) or r


def target_state_of(saved: dict, like: dict) -> dict:
    """A checkpoint's ``target`` in a plain Q network's ``state_dict`` keys (``like``'s).

    The vectorised engine saves the target net's own ``state_dict``; the single-seed loop saves
    the loss's target parameters (``DQNLoss.target_value_network_params``), whose keys carry the
    actor's module path in front of the network's (e.g. ``module.0.module.features.0.weight``):
    each network key is matched to the one saved key equal to it or ending in ``.KEY``."""
    out = {}
    for key in like:
        hits = [k for k in saved if k == key or k.endswith("." + key)]
        if len(hits) != 1:
            raise KeyError(f"target network key {key}: {len(hits)} matches in the checkpoint")
        out[key] = saved[hits[0]]
    return out


@torch.no_grad()
def warm_start(qnet: torch.nn.Module, init: str | Path, terrain: Terrain, agent: Any, env: Any,
               target: torch.nn.Module | None = None) -> str:
    """Initialise ``qnet`` (and ``target``, if given) from ``init``; returns what was loaded.
    One-line errors on a mismatch."""
    if agent.get("init_replay"):
        raise HopperError("agent.init_replay is not supported: a finished run's checkpoint holds no replay "
                          "memory (the warm start loads the network and its target only)")
    path = PRETRAINED if str(init) == "pretrained" else Path(str(init))
    if is_planner_file(path):
        if not isinstance(qnet, QTable):
            raise HopperError("agent.init: a planner checkpoint initialises a Q table (agent.table=true, "
                              "env.observation=index, e.g. agent=tabular)")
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
        if target is not None:
            target.load_state_dict(qnet.state_dict())  # a plan has no separate target: the same table
        return f"planner {path}"
    # (hopper_rl.train.checkpoint sits above this layer, so the run checkpoint is read here)
    if not path.is_file():
        raise HopperError(f"agent.init: checkpoint not found: {path}")
    try:
        ckpt = load_data_only(path)
    except HopperError as exc:
        raise HopperError(f"agent.init: {exc}") from None
    if not isinstance(ckpt, dict) or not isinstance(ckpt.get("qnet"), dict):
        raise HopperError(f"agent.init: {path}: neither a planner nor a run checkpoint")
    try:
        qnet.load_state_dict(ckpt["qnet"])
        if target is not None:
            if not isinstance(ckpt.get("target"), dict):
                raise HopperError(f"agent.init: {path} holds no target network")
            target.load_state_dict(target_state_of(ckpt["target"], ckpt["qnet"]))
    except (RuntimeError, KeyError, TypeError) as exc:
        first = str(exc).split("\n")[0].strip("'\"")
        raise HopperError(f"agent.init: {path} holds another network: {first}") from None
    return f"checkpoint {path}"
