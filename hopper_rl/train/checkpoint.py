"""Checkpoints: the Q network, its target copy, the optimiser, and what built them."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hopper_rl.errors import HopperError
from hopper_rl.terrain import Terrain

FORMAT = "hopper_rl.checkpoint/1"


def atomic_save(obj: Any, path: Path) -> None:
    """Write to a temporary file, then rename: a crash never leaves a half-written checkpoint."""
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def terrain_state(terrain: Terrain) -> dict:
    return {
        "levels": terrain.levels.tolist(), "start": list(terrain.start), "goal": list(terrain.goal),
        "name": terrain.name, "perturbed": [list(c) for c in terrain.perturbed],
        "altitude": None if terrain.altitude is None else terrain.altitude.tolist(),
    }


def terrain_from_state(state: dict) -> Terrain:
    altitude = state.get("altitude")
    return Terrain(np.array(state["levels"], dtype=np.int64), tuple(state["start"]), tuple(state["goal"]),
                   name=state["name"], perturbed=tuple(tuple(c) for c in state["perturbed"]),
                   altitude=None if altitude is None else np.array(altitude))


def load_checkpoint(path: str | Path) -> dict:
    """Load and check a checkpoint; anything that is not one of ours is a one-line error."""
    path = Path(path)
    if not path.is_file():
        raise HopperError(f"checkpoint not found: {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for a corrupt file
        raise HopperError(f"{path}: not a readable checkpoint ({type(exc).__name__})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise HopperError(f"{path}: not a hopper_rl checkpoint (expected format {FORMAT})")
    return ckpt
