"""The recorder interface the training loop calls; this base class records nothing (mode ``off``)."""

from __future__ import annotations

from types import TracebackType

from hopper_rl.terrain.level_map import Cell, Terrain


class Recorder:
    """No-op recorder. Every method is safe to call in any order, any number of times."""

    def start(self, terrain: Terrain, oracle_path: list[Cell] | None) -> None:
        """Log the static scene: level map, start/goal, perturbed cells, oracle path, 3-D terrain."""

    def log_episodes(self, rows: list[dict]) -> None:
        """Per-episode metrics (buffered, sent in batches)."""

    def log_trajectory(self, episode: int, frames: int, cells: list[Cell]) -> None:
        """A training episode's cell path; the recorder keeps only every k-th episode."""

    def log_greedy(
        self, episode: int, frames: int, path: list[Cell], reached: bool, energy: float | None
    ) -> None:
        """The greedy policy's path at an evaluation (always kept)."""

    def close(self) -> None:
        """Flush and finish. Idempotent."""

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
