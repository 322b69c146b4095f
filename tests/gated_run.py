"""``python tests/gated_run.py ARGS`` is ``python -m hopper_rl.run ARGS`` held once at a known point.

Why: a test that signals (or kills) a training subprocess "after it has logged a few episodes"
races the run: on a fast or idle machine a short run can finish before the signal lands, and the
test fails by timing. Here the run holds itself: when a CSV log whose path ends with
``$HOPPER_GATE_FILE`` has received ``$HOPPER_GATE_ROWS`` rows (counted from when
``checkpoint.pt`` appeared beside it if ``$HOPPER_GATE_AFTER_CHECKPOINT`` is set), the write that
got there creates ``$HOPPER_GATE_DIR/ready`` and waits until ``$HOPPER_GATE_DIR/go`` exists. The
test sends its signal while the run is held, then creates ``go``; everything else is the real
command line (Hydra, the signal handlers, exit codes, files).
"""

from __future__ import annotations

import os
import runpy
import sys
import time
from pathlib import Path

from hopper_rl.train import metrics

GATE = Path(os.environ["HOPPER_GATE_DIR"])
SUFFIX = os.environ["HOPPER_GATE_FILE"]
NEED = int(os.environ["HOPPER_GATE_ROWS"])
AFTER_CHECKPOINT = bool(os.environ.get("HOPPER_GATE_AFTER_CHECKPOINT"))
HOLD_LIMIT_S = 600.0  # only against a test that never releases the gate (it has failed already)

_write = metrics.CsvLog.write
_rows: dict[str, int] = {}
_held = False


def _gated_write(self: metrics.CsvLog, rows: list[dict]) -> None:
    global _held
    _write(self, rows)
    name = str(self.file.name)
    if _held or not name.endswith(SUFFIX):
        return
    if AFTER_CHECKPOINT and not (Path(name).parent / "checkpoint.pt").exists():
        return
    _rows[name] = _rows.get(name, 0) + len(rows)
    if _rows[name] < NEED:
        return
    _held = True
    (GATE / "ready").touch()
    deadline = time.monotonic() + HOLD_LIMIT_S
    while not (GATE / "go").exists():  # signals are handled here, in the main thread
        if time.monotonic() > deadline:
            raise SystemExit("gated_run: never released")
        time.sleep(0.02)


metrics.CsvLog.write = _gated_write  # type: ignore[method-assign]

if __name__ == "__main__":
    sys.argv = ["hopper_rl.run", *sys.argv[1:]]
    runpy.run_module("hopper_rl.run", run_name="__main__", alter_sys=True)
