"""Per-episode metrics of batched rovers, and the run-level indicators of Table 3.

Definitions (also in the README):
- **accumulated Qtarget** of an episode: the sum over its transitions of the TD target
  ``y = r + γ (1 - terminated) Q_target(s', a*)`` the agent's own loss would use for them, taken
  with the target network at the time of the step. Figs. 13 and 18 plot this per episode; it
  rises as Q learns and settles once the path has converged.
- **first success** (indicators 1 and 2): the first training episode that ends in the goal:
  cumulative frames, wall seconds, episode number.
- **converged episode** (indicator 3): the episode count at the first greedy evaluation from which
  every later evaluation gives the same path, one that reaches the goal; ``None`` otherwise.
"""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

EPISODE_FIELDS = ["episode", "frames", "seconds", "steps", "return", "success", "epsilon", "loss",
                  "qtarget"]
EVAL_FIELDS = ["episode", "frames", "seconds", "reached", "energy", "steps", "discounted_return",
               "energy_gap", "value_change", "path"]


@dataclass
class Convergence:
    """Greedy evaluations over training; the converged episode is read off at the end."""

    evals: list[dict] = field(default_factory=list)

    def add(self, row: dict) -> None:
        self.evals.append(row)

    def stable_for(self) -> int:
        """How many evaluations in a row (ending now) gave the current path, if it reaches the goal."""
        if not self.evals or not self.evals[-1]["reached"]:
            return 0
        last, k = self.evals[-1]["path"], 0
        for row in reversed(self.evals):
            if row["path"] != last:
                break
            k += 1
        return k

    def settled_for(self, value_tol: float | None = None) -> int:
        """Like :meth:`stable_for`, counting only evaluations whose values (max_a Q of every cell)
        moved by at most ``value_tol`` since the one before: the stopping rule. A path can stay put
        while a better route's values are still on their way from the goal; a settled value
        function cannot hide one among the transitions it has learned from."""
        k = self.stable_for()
        if value_tol is None:
            return k
        n = 0
        for row in reversed(self.evals[len(self.evals) - k:]):
            if row["value_change"] > float(value_tol):
                break
            n += 1
        return n

    def converged_episode(self) -> int | None:
        k = self.stable_for()
        return None if k == 0 else int(self.evals[len(self.evals) - k]["episode"])


class CsvLog:
    """Append-only CSV written row by row and flushed, so an interrupted run keeps what it had."""

    def __init__(self, path: Path, fields: list[str], append: bool = False) -> None:
        new = not (append and path.exists())
        self.file = path.open("a" if not new else "w", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=fields, extrasaction="ignore")
        if new:
            self.writer.writeheader()

    def write(self, rows: list[dict]) -> None:
        self.writer.writerows(rows)
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def csv_row_count(path: Path) -> int:
    """Data rows of a CSV written by :class:`CsvLog` (quoted fields may hold commas)."""
    with path.open(newline="") as f:
        return max(0, sum(1 for _ in csv.reader(f)) - 1)


def truncate_csv(path: Path, rows: int) -> None:
    """Keep the header and the first ``rows`` data rows, atomically.

    A run killed after its last checkpoint (SIGKILL, power loss) has logged rows the checkpoint
    does not know about; resuming from the checkpoint replays those frames, so the rows go."""
    with path.open(newline="") as f:
        lines = list(csv.reader(f))
    if len(lines) - 1 < rows:
        raise ValueError(f"{path} has {max(0, len(lines) - 1)} rows, the checkpoint counted {rows}")
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        csv.writer(f).writerows(lines[: rows + 1])
    os.replace(tmp, path)


def _number(text: str) -> float | int | None:
    if text == "":
        return None
    value = float(text)
    return int(value) if value.is_integer() and "." not in text and "e" not in text.lower() else value


def read_episode_rows(path: Path) -> list[dict]:
    """episodes.csv back as the rows the engine wrote (numbers, not strings)."""
    with path.open(newline="") as f:
        return [{k: _number(v) for k, v in row.items()} for row in csv.DictReader(f)]


def read_eval_rows(path: Path) -> list[dict]:
    """evals.csv back as rows; ``path`` as a list of ``(x, y)`` cells, ``reached`` as a bool."""
    out = []
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            parsed: dict[str, Any] = {k: _number(v) for k, v in row.items() if k != "path"}
            parsed["path"] = [tuple(c) for c in json.loads(row["path"])]
            parsed["reached"] = bool(parsed["reached"])
            out.append(parsed)
    return out
