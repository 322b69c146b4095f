"""Recording layer: what a training run logs for the Rerun viewer.

``make_recorder(cfg.record, run_dir, run_name)`` returns a no-op :class:`Recorder` for mode ``off``
and a :class:`~hopper_rl.record.rerun_recorder.RerunRecorder` otherwise. rerun is imported only
then, so ``mode: off`` runs (and imports of this package) stay light.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping
from typing import Any

from hopper_rl.errors import HopperError
from hopper_rl.record.base import Recorder

__all__ = ["MODES", "Recorder", "make_recorder"]

MODES = ("off", "save", "spawn", "connect", "serve")
DEFAULTS: dict[str, Any] = {
    "mode": "save",
    "path": "recording.rrd",
    "trajectory_every": 10,
    "flush_every": 500,
    "connect_url": "rerun+http://127.0.0.1:9876/proxy",
    "serve_port": 9090,
    "success_window": 100,
}


def _get(cfg: Any, key: str) -> Any:
    """Read a key from an OmegaConf DictConfig, a dict, or None, falling back to DEFAULTS."""
    if cfg is None:
        return DEFAULTS[key]
    if isinstance(cfg, Mapping) or hasattr(cfg, "get"):
        value = cfg.get(key, None)
    else:
        value = getattr(cfg, key, None)
    return DEFAULTS[key] if value is None else value


def make_recorder(cfg: Any, run_dir: pathlib.Path, run_name: str) -> Recorder:
    """Build the recorder the ``record`` config node asks for; ``path`` is relative to ``run_dir``."""
    mode = str(_get(cfg, "mode")).lower()
    if mode not in MODES:
        raise HopperError(f"record.mode must be one of {', '.join(MODES)}; got {mode!r}")
    if mode == "off":
        return Recorder()
    from hopper_rl.record.rerun_recorder import RerunRecorder

    path = pathlib.Path(str(_get(cfg, "path")))
    if not path.is_absolute():
        path = pathlib.Path(run_dir) / path
    return RerunRecorder(
        path,
        run_name,
        mode=mode,
        trajectory_every=int(_get(cfg, "trajectory_every")),
        flush_every=int(_get(cfg, "flush_every")),
        connect_url=str(_get(cfg, "connect_url")),
        serve_port=int(_get(cfg, "serve_port")),
        success_window=int(_get(cfg, "success_window")),
    )
