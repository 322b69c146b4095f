"""The one exception type the entry points turn into a one-line error and a non-zero exit."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any


class HopperError(ValueError):
    """Bad input or an impossible request (bad map, unreachable goal, invalid setting)."""


EXIT_BAD_INPUT = 2


def exit_on_error(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Wrap an entry point so a :class:`HopperError` prints ``error: ...`` and exits 2.

    Hydra's own error handler would print a traceback; we catch our errors before it sees them.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except HopperError as exc:
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(EXIT_BAD_INPUT)

    return wrapper
