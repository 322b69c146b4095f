"""Environment layer: the rover's rules and the batched TorchRL environment, with the factory
:func:`make_env` for the ``env`` config node."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hopper_rl.env.rules import ACTION_NAMES, MoveKind, Rewards, move, transition_table
from hopper_rl.errors import HopperError
from hopper_rl.terrain import Terrain

if TYPE_CHECKING:
    from hopper_rl.env.hopper_env import HopperEnv

__all__ = ["ACTION_NAMES", "HopperEnv", "MoveKind", "Rewards", "make_env", "make_rewards", "move",
           "transition_table"]


def __getattr__(name: str) -> Any:
    # The TorchRL environment pulls in torch; the planner needs only the rules, so load it lazily.
    if name == "HopperEnv":
        from hopper_rl.env.hopper_env import HopperEnv

        return HopperEnv
    raise AttributeError(name)


def make_rewards(cfg: Any) -> Rewards:
    """``env.reward`` -> :class:`Rewards` (one-line error on a non-number or a positive cost)."""
    try:
        return Rewards(**{k: float(v) for k, v in dict(cfg).items()})
    except (TypeError, ValueError) as exc:
        if isinstance(exc, HopperError):
            raise
        raise HopperError(f"env.reward: {exc}") from None


def make_env(cfg: Any, terrain: Terrain, seed: int | None = None, **overrides: Any) -> HopperEnv:
    """Build :class:`HopperEnv` from the ``env`` config node; keyword ``overrides`` win."""
    kwargs = dict(
        num_envs=int(cfg.num_envs),
        rewards=make_rewards(cfg.reward),
        off_map=str(cfg.off_map),
        max_steps=int(cfg.max_steps),
        observation=str(cfg.observation),
        patch_radius=int(cfg.get("patch_radius", 2)),
        start_mode=str(cfg.get("start_mode", "fixed")),
        seed=seed,
        device=cfg.get("device", "cpu"),
        slip=float(cfg.get("slip", 0.0)),
    )
    kwargs.update(overrides)
    from hopper_rl.env.hopper_env import HopperEnv

    return HopperEnv(terrain, **kwargs)
