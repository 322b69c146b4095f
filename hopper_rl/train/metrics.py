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
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

EPISODE_FIELDS = ["episode", "frames", "seconds", "steps", "return", "success", "epsilon", "loss",
                  "qtarget"]
EVAL_FIELDS = ["episode", "frames", "seconds", "reached", "energy", "steps", "discounted_return",
               "energy_gap", "value_change", "path"]


class EpisodeTracker:
    """Running return/steps/Qtarget/loss of each of N rovers, emitting a row per finished episode.

    Rover 0's cells are kept too, so a trajectory per episode can be recorded cheaply."""

    def __init__(self, num_envs: int, start_cell: tuple[int, int]) -> None:
        self.n = num_envs
        self.ret = torch.zeros(num_envs)
        self.steps = torch.zeros(num_envs, dtype=torch.int64)
        self.qtarget = torch.zeros(num_envs)
        self.loss_mark = torch.zeros(num_envs)  # loss sum when the episode began
        self.count_mark = torch.zeros(num_envs)
        self.episodes = 0
        self.trajectory: list[tuple[int, int]] = [start_cell]
        self.finished_trajectory: list[tuple[int, int]] | None = None
        self.start_cell = start_cell

    def update(self, reward: torch.Tensor, done: torch.Tensor, success: torch.Tensor,
               qtarget: torch.Tensor, next_cell0: list[list[int]], frames_at: list[int],
               seconds: float, epsilon: float, loss_sum: float, loss_count: int) -> list[dict]:
        """``reward``/``done``/``success``/``qtarget`` are (N, T); returns the finished episodes."""
        rows: list[dict] = []
        self.finished_trajectory = None
        for t in range(reward.shape[1]):
            self.ret += reward[:, t]
            self.qtarget += qtarget[:, t]
            self.steps += 1
            self.trajectory.append(tuple(next_cell0[t]))
            finished = done[:, t].nonzero().flatten().tolist()
            for i in finished:
                count = loss_count - self.count_mark[i].item()
                loss = (loss_sum - self.loss_mark[i].item()) / count if count else math.nan
                self.episodes += 1
                rows.append({
                    "episode": self.episodes, "frames": frames_at[t], "seconds": round(seconds, 3),
                    "steps": int(self.steps[i]), "return": float(self.ret[i]),
                    "success": int(success[i, t]), "epsilon": float(epsilon), "loss": float(loss),
                    "qtarget": float(self.qtarget[i]),
                })
                if i == 0:
                    self.finished_trajectory = self.trajectory
                    rows[-1]["_trajectory"] = self.trajectory
                    self.trajectory = [self.start_cell]
            if finished:
                idx = torch.tensor(finished)
                self.ret[idx] = 0.0
                self.qtarget[idx] = 0.0
                self.steps[idx] = 0
                self.loss_mark[idx] = loss_sum
                self.count_mark[idx] = loss_count
        return rows

    def state_dict(self) -> dict[str, Any]:
        """The rovers' running episodes, so a resumed run finishes them as if never stopped."""
        return {"ret": self.ret.clone(), "steps": self.steps.clone(), "qtarget": self.qtarget.clone(),
                "loss_mark": self.loss_mark.clone(), "count_mark": self.count_mark.clone(),
                "episodes": self.episodes, "trajectory": list(self.trajectory)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for key in ("ret", "steps", "qtarget", "loss_mark", "count_mark"):
            getattr(self, key).copy_(state[key])
        self.episodes = int(state["episodes"])
        self.trajectory = list(state["trajectory"])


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
    """episodes.csv back as the rows :class:`EpisodeTracker` emitted (numbers, not strings)."""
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
