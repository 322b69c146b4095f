"""One progress bar for a whole sweep, and one end screen for it (Hydra callbacks, ``conf/config.yaml``).

:class:`SweepProgress` (basic and joblib launchers): jobs run one after another in this process
or in worker processes, each with its own bar, which for a sweep says little (job 3 of 8 at 40 %
of its frames: how long for the sweep?). Instead one bar counts the frames done across all jobs
against the sweep's total, with tqdm's rate and ETA, and the jobs' own bars are switched off
(``hopper_rl.run`` reads :data:`ENV`). The bar reads what the jobs write anyway -- the
``frames`` of the last row of each job's ``episodes.csv`` (written and flushed per episode),
``summary.json`` (done: its frames), ``failed.json`` (no frames to wait for) -- so it works
across processes with no channel of its own; it lags by at most one episode per job. Other
launchers are left alone: the vectorised one draws its own bar for all its agents, and submitit,
Ray and Slurm jobs run elsewhere.

:class:`SweepSummary` (every launcher): at the end, one screen for the sweep's jobs -- what was
trained, each job's first success and greedy path against the exact optimum, the paper's
numbers where the experiment is one of Table 3's, beside them the committed pre-trained planner
scored zero-shot on the same maps against the same optimum (measured at the end of every sweep, a
second or two per map: :func:`hopper_rl.train.planner_eval.sweep_maps`), where the recordings are
and the command that shows the whole sweep (:func:`hopper_rl.train.report.format_sweep_summary`).
"""

from __future__ import annotations

import json
import os
import sys
import threading
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

ENV = "HOPPER_SWEEP_PROGRESS"  # "1" while a sweep bar runs: jobs then draw none of their own
LAUNCHERS = ("BasicLauncher", "JoblibLauncher")
POLL_S = 1.0


def sweep_job_count(config: DictConfig) -> int | None:
    """Jobs the sweep's overrides expand to (the basic sweeper's Cartesian product), or None."""
    try:
        from hydra.core.override_parser.overrides_parser import OverridesParser

        task = list(config.hydra.overrides.task)
        params = config.hydra.sweeper.get("params") or {}
        task += [f"{k}={v}" for k, v in params.items()]
        count = 1
        for o in OverridesParser.create().parse_overrides(task):
            if o.is_sweep_override():
                count *= len(list(o.sweep_string_iterator()))
        return count
    except Exception:  # noqa: BLE001 - an unusual sweeper: no bar rather than a crash
        return None


def last_frames(csv_path: Path) -> int:
    """The ``frames`` value of the last complete row of an ``episodes.csv`` (0 if none yet).

    Reads only the file's tail: the log grows to megabytes in a long run and is polled every second.
    """
    try:
        with csv_path.open("rb") as f:
            header = f.readline().decode().strip().split(",")
            col = header.index("frames")
            size = f.seek(0, os.SEEK_END)
            f.seek(max(0, size - 4096))
            lines = f.read().decode(errors="replace").split("\n")
    except (OSError, ValueError):
        return 0
    # the last line may be half-written: take the last one that ends with a newline
    for line in reversed(lines[:-1]):
        parts = line.split(",")
        if len(parts) > col and parts[col].isdigit():
            return int(parts[col])
    return 0


def job_frames(job_dir: Path, default_total: int) -> tuple[int, int]:
    """``(frames done, frames expected)`` of one job directory."""
    summary = job_dir / "summary.json"
    if summary.is_file():
        try:
            frames = int(json.loads(summary.read_text())["frames"])
            return frames, frames  # done; a job that stopped early no longer counts its budget
        except (OSError, ValueError, KeyError):
            pass
    if (job_dir / "failed.json").is_file():
        return 0, 0
    total = default_total
    cfg_file = job_dir / ".hydra" / "config.yaml"
    if cfg_file.is_file():
        try:
            total = int(OmegaConf.load(cfg_file).collector.total_frames)
        except Exception:  # noqa: BLE001 - half-written or foreign: keep the sweep's default
            pass
    return min(last_frames(job_dir / "episodes.csv"), total), total


def sweep_frames(sweep_dir: Path, n_jobs: int, default_total: int) -> tuple[int, int, int]:
    """``(frames done, frames expected, jobs finished)`` over a sweep's numbered job directories."""
    done = total = finished = 0
    for i in range(n_jobs):
        d = sweep_dir / str(i)
        if not d.is_dir():
            total += default_total
            continue
        f, t = job_frames(d, default_total)
        done, total = done + f, total + t
        finished += (d / "summary.json").is_file() or (d / "failed.json").is_file()
    return done, total, finished


def _is_training_sweep(config: DictConfig) -> bool:
    """A sweep of ``hopper_rl.run`` (the config tree is shared with plan and evaluate)."""
    return OmegaConf.select(config, "hydra.job.name", default="") == "run"


class SweepProgress(Callback):
    def __init__(self) -> None:
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # joblib's launcher pickles Hydra's context, callbacks included, to send each job to a worker;
    # the worker has no use for the driver's bar, so it gets a fresh, idle instance.
    def __getstate__(self) -> dict:
        return {}

    def __setstate__(self, state: dict) -> None:
        self.__init__()

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        target = str(config.hydra.launcher.get("_target_", ""))
        if not _is_training_sweep(config) or not config.get("progress", True) \
                or not any(target.endswith(n) for n in LAUNCHERS):
            return
        n_jobs = sweep_job_count(config)
        default_frames = OmegaConf.select(config, "collector.total_frames", default=None)
        if not n_jobs or default_frames is None:
            return
        os.environ[ENV] = "1"  # joblib's workers start after this and inherit it
        sweep_dir = Path(str(config.hydra.sweep.dir))
        default_total = int(default_frames)
        self._stop.clear()
        self._thread = threading.Thread(target=self._watch, args=(sweep_dir, n_jobs, default_total),
                                        name="sweep-progress", daemon=True)
        self._thread.start()

    def _watch(self, sweep_dir: Path, n_jobs: int, default_total: int) -> None:
        from tqdm import tqdm

        bar = tqdm(total=n_jobs * default_total, unit="frame", desc=f"sweep of {n_jobs} jobs", dynamic_ncols=True,
                   mininterval=POLL_S if sys.stderr.isatty() else 10.0, unit_scale=True)
        try:
            while True:
                stopping = self._stop.wait(POLL_S)
                done, total, finished = sweep_frames(sweep_dir, n_jobs, default_total)
                bar.total = max(total, 1)
                bar.update(done - bar.n)  # update (not n=): tqdm's rate and ETA come from it
                bar.set_postfix_str(f"{finished}/{n_jobs} jobs done", refresh=False)
                if stopping:
                    break
        finally:
            bar.close()

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=10)
            self._thread = None
        os.environ.pop(ENV, None)


class SweepSummary(Callback):
    """``planner``: a planner checkpoint (``pretrained``: the committed ``checkpoints/pretrained.pt``)
    scored zero-shot on the sweep's maps for the end screen, beside the trained jobs; null: none
    (``hydra.callbacks.sweep_summary.planner=null``)."""

    def __init__(self, planner: str | None = None) -> None:
        self.planner = planner

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        from hopper_rl.train.report import format_sweep_summary

        if not _is_training_sweep(config):
            return
        sweep_dir = Path(str(config.hydra.sweep.dir))
        jobs = sorted((p for p in sweep_dir.iterdir() if p.is_dir() and p.name.isdigit()), key=lambda p: int(p.name)) \
            if sweep_dir.is_dir() else []
        if not jobs:
            return
        print(format_sweep_summary(jobs, sweep_dir, self._planner_lines(jobs)), file=sys.stderr, flush=True)

    def _planner_lines(self, jobs: list[Path]) -> list[str]:
        if self.planner is None:
            return []
        from hopper_rl.errors import HopperError
        from hopper_rl.evaluate import PRETRAINED
        from hopper_rl.train.planner_eval import sweep_maps
        from hopper_rl.train.report import format_planner_lines

        path = PRETRAINED if str(self.planner) == "pretrained" else Path(str(self.planner))
        try:
            return format_planner_lines(sweep_maps(jobs, path), path)
        except HopperError as exc:  # the jobs' results still deserve their screen
            return [f"  planner   : not scored: {exc}"]
