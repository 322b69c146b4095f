"""Reading a ``.pt`` file as data: ``torch.load(weights_only=True)``, never the full unpickler.

A checkpoint comes from outside the process (``checkpoint=PATH``, ``agent.init=PATH``, the run
directory ``resume=true`` finds), and the full unpickler may call any importable function on load
(a ``__reduce__`` returning ``os.system``), before a single key could be checked. ``weights_only``
rebuilds tensors and plain containers only (dict, list, tuple, str, int, float, bool, None), so
every checkpoint this project writes holds only those (the engine's resume state is tensors,
numbers, strings and lists: :meth:`hopper_rl.train.engine._GroupRun.agent_state`).
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path
from typing import Any

import torch

from hopper_rl.errors import HopperError


def load_data_only(path: Path) -> Any:
    """``torch.load(path, weights_only=True)`` on the CPU; a file it cannot or will not read is a
    one-line :class:`HopperError`: ``not a loadable checkpoint: not data-only`` for one that names
    functions or classes beyond tensors and plain containers, ``not a readable checkpoint`` for
    anything else (random bytes, a truncated file: weights_only refuses those too, as broken pickles)."""
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        names = refused_globals(path, str(exc))
        if names:
            shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
            raise HopperError(f"{path}: not a loadable checkpoint: not data-only (it names {shown}); a checkpoint "
                              "holds only tensors, numbers, strings and containers (nothing in this file was run)"
                              ) from None
        raise HopperError(f"{path}: not a readable checkpoint (UnpicklingError)") from None
    except Exception as exc:  # noqa: BLE001 (torch raises many types for a corrupt file)
        raise HopperError(f"{path}: not a readable checkpoint ({type(exc).__name__})") from None


def refused_globals(path: Path, message: str) -> list[str]:
    """The functions and classes outside weights_only's allow-list that a refused file names:
    read from its pickle's opcodes without running them (torch's own scan, for the zip format
    ``torch.save`` writes), or else from torch's message (``... GLOBAL posix.system ...``, the
    older format). Empty for a file that is no pickle at all."""
    try:
        names = sorted(torch.serialization.get_unsafe_globals_in_checkpoint(path))
    except Exception:  # noqa: BLE001 (not a zip file: random bytes, or torch's legacy format)
        names = []
    return names or re.findall(r"\bGLOBAL ([\w.]+)", message)
