"""Running a ``@hydra.main`` entry point so that a command line that does not compose is one line.

Hydra reports a composition error (a key a schema lacks, a value of the wrong type, a group option
that does not exist) on several lines and exits 1. Through :func:`run_entry` it is one line,
``error: <Hydra's message>; did you mean <the closest valid name>?``, and exit status 2, as for
every other bad input (:mod:`hopper_rl.errors`). Hydra's own, documented switch
``HYDRA_FULL_ERROR=1`` hands the exception to the caller instead of printing it; anything that is
not a config error still ends in Python's traceback.
"""

from __future__ import annotations

import difflib
import os
import sys
from collections.abc import Callable
from dataclasses import fields, is_dataclass
from typing import Any

from hydra.errors import HydraException, MissingConfigException
from hydra.types import RunMode
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from hopper_rl.errors import EXIT_BAD_INPUT


def closest(name: str, candidates: list[str]) -> str | None:
    """The candidate closest to a mistyped ``name`` (difflib), case and word order aside
    (``b`` -> ``B``, ``dueling_double`` -> ``double_dueling``); None when nothing is close."""
    def forms(text: str) -> tuple[str, str]:
        low = text.lower()
        return low, "_".join(sorted(low.split("_")))

    best, score = None, 0.0
    for cand in candidates:
        ratio = max(difflib.SequenceMatcher(None, a, b).ratio() for a, b in zip(forms(name), forms(cand), strict=True))
        if ratio > score:
            best, score = cand, ratio
    return best if score >= 0.6 else None


def _valid_keys(cause: OmegaConfBaseException) -> list[str]:
    """The keys that the node a missing key was looked up in does have."""
    parent = getattr(cause, "parent_node", None)
    if isinstance(parent, DictConfig):
        return [str(k) for k in parent.keys()]
    kind = getattr(cause, "object_type", None)
    return [f.name for f in fields(kind)] if is_dataclass(kind) else []


def one_line(exc: BaseException) -> str:
    """Hydra's / OmegaConf's message on one line, with a suggestion where a name was mistyped."""
    if isinstance(exc, MissingConfigException) and exc.missing_cfg_file and exc.options:
        group, _, option = exc.missing_cfg_file.rpartition("/")
        hint = closest(option, list(exc.options))
        message = f"{group}={option}: no such option (options: {', '.join(exc.options)})"
        return message + (f"; did you mean {group}={hint}?" if hint else "")
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    cause = exc.__cause__
    if isinstance(cause, OmegaConfBaseException):
        detail = str(cause).splitlines()[0].strip()
        full_key = getattr(cause, "full_key", None)
        head = lines[0].removesuffix(".") if lines else ""
        message = f"{head}: {detail}" if head else detail
        if full_key and "not in" in detail:
            parent, _, key = str(full_key).rpartition(".")
            hint = closest(key, _valid_keys(cause))
            if hint:
                message += f"; did you mean {parent + '.' if parent else ''}{hint}?"
            else:  # Hydra's own advice ("To append to your config use +KEY=VALUE")
                message += "".join(f"; {line}" for line in lines[1:2])
        return message
    return " ".join(lines)


def continue_hint(hc: Any, run_dir: Any) -> str:
    """How to continue an interrupted run (``hc``: its HydraConfig): the same command in the same
    directory (the sweep's in a multirun) with ``resume=true``."""
    where = f"hydra.sweep.dir={hc.sweep.dir}" if hc.mode == RunMode.MULTIRUN else f"hydra.run.dir={run_dir}"
    return f"to continue, run the same command with {where} resume=true"


def run_entry(main: Callable[[], Any]) -> None:
    """Call ``main`` (a ``@hydra.main`` function); a config error becomes ``error: ...`` on one line
    and exit status 2."""
    import hopper_rl.schema  # noqa: F401  (the schemas in the store, should Hydra's plugin scan not find them)

    os.environ.setdefault("HYDRA_FULL_ERROR", "1")
    try:
        main()
    except (HydraException, OmegaConfBaseException) as exc:
        print(f"error: {one_line(exc)}", file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)
