"""Logging through one fan-out: the CSV logs and the Rerun recording, each owning its
open / resume / flush / close.

The loop calls :class:`Sinks` with finished episodes and greedy evaluations; it never opens a file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from hopper_rl.errors import HopperError
from hopper_rl.record import Recorder, make_recorder
from hopper_rl.terrain import Terrain
from hopper_rl.train.metrics import (
    EPISODE_FIELDS,
    EVAL_FIELDS,
    CsvLog,
    csv_row_count,
    read_episode_rows,
    read_eval_rows,
    truncate_csv,
)

EPISODES_CSV, EVALS_CSV = "episodes.csv", "evals.csv"


def check_csv_rows(run_dir: Path, rows: dict[str, int]) -> None:
    """Refuse a resume whose CSV logs hold fewer rows than its checkpoint counted; checks both
    logs before either is touched."""
    try:
        short = [f"{name} has {csv_row_count(run_dir / name)} rows, the checkpoint {n}"
                 for name, n in rows.items() if csv_row_count(run_dir / name) < n]
    except OSError as exc:
        short = [str(exc)]
    if short:
        raise HopperError(f"cannot resume: the run's CSV logs do not match its checkpoint ({'; '.join(short)})")


class CsvSink:
    """``episodes.csv`` and ``evals.csv``. On resume, rows logged after the checkpoint (a hard kill
    after a periodic one) are about to be replayed: they are dropped first, so every episode
    appears once; call :func:`check_csv_rows` before."""

    def __init__(self, run_dir: Path, resume_rows: dict[str, int] | None = None) -> None:
        if resume_rows is not None:
            for name, n in resume_rows.items():
                truncate_csv(run_dir / name, n)
        append = resume_rows is not None
        self.episodes = CsvLog(run_dir / EPISODES_CSV, EPISODE_FIELDS, append=append)
        self.evals = CsvLog(run_dir / EVALS_CSV, EVAL_FIELDS, append=append)

    def log_episodes(self, rows: list[dict]) -> None:
        self.episodes.write(rows)

    def log_eval(self, row: dict) -> None:
        self.evals.write([row])

    def close(self) -> None:
        self.episodes.close()
        self.evals.close()


class RerunSink:
    """The recording. One file per segment: a finished ``.rrd`` cannot be appended to, so resume
    ``k`` writes ``<stem>.resume<k>.rrd`` and first replays the episode metrics and greedy
    evaluations logged so far (from the CSV logs), so the newest file shows the whole run."""

    def __init__(self, record: DictConfig, run_dir: Path, run_name: str, terrain: Terrain,
                 oracle_path: list, resumes: int) -> None:
        cfg: Any = OmegaConf.to_container(record, resolve=True)
        if resumes:
            rrd = Path(str(cfg.get("path") or "recording.rrd"))
            cfg["path"] = str(rrd.with_name(f"{rrd.stem}.resume{resumes}{rrd.suffix}"))
        self.recorder: Recorder = make_recorder(cfg, run_dir, run_name)
        self.recorder.start(terrain, oracle_path)
        if resumes:
            for row in read_eval_rows(run_dir / EVALS_CSV):
                self.recorder.log_greedy(row["episode"], row["frames"], row["path"], row["reached"], row["energy"])
            self.recorder.log_episodes(read_episode_rows(run_dir / EPISODES_CSV))

    def log_episodes(self, rows: list[dict]) -> None:
        self.recorder.log_episodes(rows)

    def log_trajectory(self, episode: int, frames: int, cells: list) -> None:
        self.recorder.log_trajectory(episode, frames, cells)

    def log_eval(self, row: dict, path: list, reached: bool) -> None:
        self.recorder.log_greedy(row["episode"], row["frames"], path, reached, row["energy"])

    def close(self) -> None:
        self.recorder.close()


class Sinks:
    """The fan-out. Opened in order (CSV first: the recording's replay reads the CSV logs); closed
    all, whatever failed."""

    def __init__(self, cfg: DictConfig, run_dir: Path, run_name: str, terrain: Terrain, oracle_path: list,
                 resumes: int, resume_rows: dict[str, int] | None) -> None:
        self.csv: CsvSink | None = None
        self.rerun: RerunSink | None = None
        try:
            self.csv = CsvSink(run_dir, resume_rows)
            self.rerun = RerunSink(cfg.record, run_dir, run_name, terrain, oracle_path, resumes)
        except BaseException:
            self.close()
            raise

    def episodes(self, rows: list[dict]) -> None:
        """Finished episodes; a row's ``_trajectory`` (rover 0's cells) goes to the recording only."""
        for row in rows:
            trajectory = row.pop("_trajectory", None)
            if trajectory is not None:
                self.rerun.log_trajectory(row["episode"], row["frames"], trajectory)
        self.csv.log_episodes(rows)
        self.rerun.log_episodes(rows)

    def evaluation(self, row: dict, path: list, reached: bool) -> None:
        self.csv.log_eval(row)
        self.rerun.log_eval(row, path, reached)

    def close(self) -> None:
        for sink in (self.csv, self.rerun):
            if sink is not None:
                sink.close()
