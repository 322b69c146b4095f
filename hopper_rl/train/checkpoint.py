"""Checkpoints: the Q network, its target copy, the optimiser, what built them, and what a resume needs.

One file, ``checkpoint.pt``, written atomically (temporary file, fsync, rename): whatever kills the
process, the file on disk is the previous complete checkpoint or the new complete one.

Keys every checkpoint has (``evaluate`` needs only these): ``format``, ``config`` (the resolved
config), ``qnet``, ``target``, ``optimizer``, ``epsilon``, ``frames``, ``episodes``, ``obs_dim``,
``terrain``; and ``status``: ``"finished"`` (the end of a run; it also holds ``summary``),
``"interrupted"`` (SIGINT/SIGTERM; ``signal`` names it) or ``"periodic"`` (``checkpoint.every_frames``).
Unfinished ones hold ``resume``: everything the engine (:mod:`hopper_rl.train.engine`) restores
with ``resume=true``, each agent's slice of its group's state (docs/engine.md).

A checkpoint is data, not code: tensors and plain containers (dict, list, tuple, str, int, float,
bool, None) only, read with ``torch.load(weights_only=True)`` (:mod:`hopper_rl.safe_load`), so a
crafted file is refused before anything in it runs; nothing is allow-listed.

Not ``torchrl.checkpoint``'s ``Checkpoint``/``RunCheckpointer``: they write a directory (or an
archive) of per-component files with rotation, while the project's contract is one
``checkpoint.pt`` that ``evaluate`` and ``analysis`` read and that is replaced atomically in one
rename (a directory cannot be); and not ``resume_config``: it re-applies a saved config, while a
resume here must *refuse* a config that differs in anything but
:data:`hopper_rl.config.NOT_LEARNING_KEYS` (:func:`config_changes`).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf

from hopper_rl.config import ADDED_KEYS, DERIVED_KEYS, NOT_LEARNING_KEYS, changes_learning
from hopper_rl.errors import HopperError
from hopper_rl.safe_load import load_data_only
from hopper_rl.terrain import Terrain

FORMAT = "hopper_rl.checkpoint/1"
# Keys a checkpoint must hold, with their types, for evaluate (and resume) to use it.
REQUIRED: dict[str, type | tuple[type, ...]] = {"config": dict, "qnet": Mapping, "obs_dim": int, "terrain": dict}
# Settings that may change between an interrupted run and its resume: those that do not change what
# is learned (how it is shown, recorded or checkpointed, and the CPU threads).
RESUMABLE_CHANGES = NOT_LEARNING_KEYS


def atomic_save(obj: Any, path: Path) -> None:
    """Write to a temporary file, fsync, then rename: a crash never leaves a half-written checkpoint."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def terrain_state(terrain: Terrain) -> dict:
    state = {
        "levels": terrain.levels.tolist(), "start": list(terrain.start), "goal": list(terrain.goal),
        "name": terrain.name, "perturbed": [list(c) for c in terrain.perturbed],
        "altitude": None if terrain.altitude is None else terrain.altitude.tolist(),
    }
    if terrain.cost_scale is not None:  # terrain=body's gravity: evaluate must score with the same costs
        state["cost_scale"] = terrain.cost_scale.tolist()
    return state


def terrain_from_state(state: dict) -> Terrain:
    try:
        altitude = state.get("altitude")
        scale = state.get("cost_scale")
        return Terrain(np.array(state["levels"], dtype=np.int64), tuple(state["start"]), tuple(state["goal"]),
                       name=state["name"], perturbed=tuple(tuple(c) for c in state["perturbed"]),
                       altitude=None if altitude is None else np.array(altitude),
                       cost_scale=None if scale is None else np.array(scale, dtype=np.float64))
    except HopperError as exc:
        raise HopperError(f"checkpoint's terrain is invalid: {exc}") from None
    except (KeyError, TypeError, ValueError) as exc:
        raise HopperError(f"checkpoint's terrain is damaged ({type(exc).__name__}: {exc})") from None


def load_checkpoint(path: str | Path) -> dict:
    """Load and check a checkpoint; anything that is not one of ours is a one-line error."""
    path = Path(path)
    if not path.is_file():
        raise HopperError(f"checkpoint not found: {path}")
    ckpt = load_data_only(path)
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise HopperError(f"{path}: not a hopper_rl checkpoint (expected format {FORMAT})")
    for key, kind in REQUIRED.items():
        if not isinstance(ckpt.get(key), kind):
            name = getattr(kind, "__name__", kind)
            raise HopperError(f"{path}: damaged checkpoint: {key!r} is missing or not a {name}")
    return ckpt


def _flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, Mapping):
        out: dict[str, Any] = {}
        for k, v in node.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out if out else {prefix[:-1]: {}}
    return {prefix[:-1]: node}


def _same(x: Any, y: Any) -> bool:
    return type(x) is type(y) and x == y  # True is not 1, 0 is not None


def config_changes(trained: Mapping, current: Mapping) -> list[str]:
    """``key: trained -> current`` for every setting (but :data:`RESUMABLE_CHANGES`) that differs.
    A TorchRL node the trained config lacks (written before the nodes existed) is not a change:
    its values come from keys compared here (:data:`hopper_rl.config.DERIVED_KEYS`); nor is a
    setting added since (:data:`hopper_rl.config.ADDED_KEYS`) at the value that keeps what the
    code did before it."""
    a, b = _flatten(trained), _flatten(current)
    derived = tuple(f"{key}." for key in DERIVED_KEYS)
    changes = []
    for key in sorted(set(a) | set(b)):
        if not changes_learning(key) or (key not in a and key.startswith(derived)):
            continue
        if key not in a and key in ADDED_KEYS and _same(b.get(key), ADDED_KEYS[key]):
            continue
        if a.get(key, "<absent>") != b.get(key, "<absent>"):
            changes.append(f"{key}: {a.get(key, '<absent>')!r} -> {b.get(key, '<absent>')!r}")
    return changes


def previous_run(cfg: Any, path: Path, terrain: Terrain) -> dict | None:
    """The checkpoint at ``path`` a run with ``cfg`` continues from (``resume=true``; finished or
    not), or None for a fresh start. One-line refusals: a fresh start where an unfinished run lies
    (forgetting ``resume=true`` must not overwrite a night's work; a finished run may be
    overwritten), and a resume whose settings (but :data:`RESUMABLE_CHANGES`) or map differ."""
    resume = bool(cfg.get("resume", False))
    if not path.exists():
        if resume:
            print(f"resume: no {path.name} in {path.parent}; starting from the beginning", file=sys.stderr)
        return None
    try:
        ckpt = load_checkpoint(path)
    except HopperError:
        if resume:
            raise
        return None  # a fresh run replaces whatever that file was
    status = ckpt.get("status", "finished")  # checkpoints from before resume support are final ones
    if not resume:
        if status != "finished":
            raise HopperError(f"{path} holds an unfinished run ({status} at frame {ckpt.get('frames')}): add "
                              f"resume=true to continue it, or choose another hydra.run.dir")
        return None
    changes = config_changes(ckpt["config"], OmegaConf.to_container(cfg, resolve=True))
    if changes:
        shown = "; ".join(changes[:3]) + (f"; and {len(changes) - 3} more" if len(changes) > 3 else "")
        raise HopperError(f"cannot resume {path}: settings differ from the checkpoint's ({shown})")
    if ckpt["terrain"] != terrain_state(terrain):
        raise HopperError(f"cannot resume {path}: the terrain differs from the checkpoint's (map file changed?)")
    if status != "finished" and not isinstance(ckpt.get("resume"), dict):
        raise HopperError(f"{path}: damaged checkpoint: no resume state")
    return ckpt


# What restoring a checkpoint from another version of the code (or a damaged one) raises.
RESTORE_ERRORS = (KeyError, RuntimeError, TypeError, ValueError, IndexError, AttributeError)


def damaged(path: Path, exc: Exception) -> HopperError:
    """The one-line refusal of a checkpoint at ``path`` that did not restore (``exc``)."""
    first = str(exc).split("\n")[0]
    return HopperError(f"cannot resume {path}: damaged or incompatible checkpoint ({type(exc).__name__}: {first})")
