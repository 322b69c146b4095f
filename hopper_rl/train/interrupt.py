"""Stopping on SIGINT/SIGTERM: TorchRL's ``StopOnSignal`` with the two rules the README promises."""

from __future__ import annotations

import signal
import sys
from typing import Any

from torchrl.checkpoint import StopOnSignal as TorchRLStopOnSignal

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopOnSignal(TorchRLStopOnSignal):
    """TorchRL's ``StopOnSignal`` (first SIGINT/SIGTERM: a stop request), with two additions: while
    :attr:`saving` (the final checkpoints are being written, well under a second) a second signal
    waits for it instead of leaving a half-finished run; and a second SIGTERM exits with 143
    (``SystemExit``), as the shell expects, where TorchRL raises ``KeyboardInterrupt`` for both."""

    def __init__(self) -> None:
        super().__init__(SIGNALS)
        self.saving = False

    @property
    def signum(self) -> int | None:
        return None if self.signal_name is None else int(signal.Signals[self.signal_name])

    def __call__(self, signal_number: int, frame: Any) -> None:
        # No printing here: a write to stderr while the main thread is inside one (tqdm) raises
        # "reentrant call"; the entry point reports the interruption afterwards.
        if self.signal_name is None or self.saving:
            self.signal_name = self.signal_name or signal.Signals(signal_number).name
            return
        self.__exit__(None, None, None)
        if signal_number == signal.SIGINT:
            raise KeyboardInterrupt
        sys.exit(128 + signal_number)
