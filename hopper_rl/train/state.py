"""The run's mutable state in one object: counters, episodes in flight, greedy evaluations.

Everything here is saved with a resumable checkpoint (:meth:`RunState.state_dict`) and put back by
:meth:`RunState.load_state_dict`; the networks, optimiser, exploration, replay memory and rovers
are the parts' own state (their ``state_dict``), saved beside it by the loop.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import torch

from hopper_rl.train.evaluation import GreedyResult
from hopper_rl.train.metrics import Convergence, EpisodeTracker
from hopper_rl.train.stopping import FixedPointCheck, TransitionModel


@dataclass
class Progress:
    """The loop's counters."""

    frames: int = 0
    updates: int = 0
    loss_sum: float = 0.0
    next_eval: int = 0
    next_checkpoint: int = 0
    first_success: dict | None = None
    recent_success: list[int] = field(default_factory=list)
    elapsed: float = 0.0  # training wall seconds before this segment
    resumes: int = 0  # how many times this run has been resumed


class RunState:
    """Counters, the rovers' running episodes, and every greedy evaluation so far."""

    def __init__(self, num_envs: int, start_cell: tuple[int, int], eval_every: int, ckpt_every: int,
                 cells: int | None = None) -> None:
        self.progress = Progress(next_eval=eval_every, next_checkpoint=ckpt_every)
        self.tracker = EpisodeTracker(num_envs, start_cell)
        self.convergence = Convergence()
        self.greedy: GreedyResult | None = None
        self.values: torch.Tensor | None = None  # V = max_a Q per cell at the last evaluation
        self.stopped_early = False
        # eval.stop_rule=fixed_point (``cells`` given): the moves tried so far, and the last check
        self.model = None if cells is None else TransitionModel(cells)
        self.fixed_point: FixedPointCheck | None = None

    def add_episodes(self, rows: list[dict]) -> None:
        """First success and the last 100 successes, from finished episodes' rows."""
        p = self.progress
        for row in rows:
            p.recent_success = (p.recent_success + [row["success"]])[-100:]
            if row["success"] and p.first_success is None:
                p.first_success = {"frames": row["frames"], "episode": row["episode"], "seconds": row["seconds"]}

    def state_dict(self) -> dict[str, Any]:
        """Tensors and plain containers only: the dataclasses go in as dicts (a checkpoint is read
        with ``torch.load(weights_only=True)``, which rebuilds no other class)."""
        return {"progress": asdict(self.progress), "tracker": self.tracker.state_dict(),
                "evals": list(self.convergence.evals), "values": self.values,
                "greedy": None if self.greedy is None else asdict(self.greedy),
                "model": None if self.model is None else self.model.state_dict(),
                "fixed_point": None if self.fixed_point is None else asdict(self.fixed_point)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.tracker.load_state_dict(state["tracker"])
        self.convergence.evals = list(state["evals"])
        self.values = state["values"]
        self.greedy = None if state["greedy"] is None else GreedyResult(**state["greedy"])
        if self.model is not None:
            self.model.load_state_dict(state["model"])
        self.fixed_point = None if state["fixed_point"] is None else FixedPointCheck(**state["fixed_point"])
        self.progress = Progress(**state["progress"])
