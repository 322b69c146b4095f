"""A Hydra launcher that trains a sweep's jobs as vectorised groups (``hydra/launcher=vectorized``).

    python -m hopper_rl.run -m +exp=terrainB seed='range(16)' hydra/launcher=vectorized

Two passes over the sweep. First every job is set up the way Hydra's basic launcher sets it up
(``hydra.core.utils.run_job``: its directory, ``.hydra/`` with the composed config, its
``run.log``, the job callbacks), with a task that only checks the job's inputs
(``hopper_rl.train.inputs.prepare``: settings, map, reachability). A job with bad input writes
``failed.json`` and prints one ``error:`` line, as ``hopper_rl.run`` does, and the others go on;
``hopper_rl.run.SweepReport`` makes the sweep exit 2 at the end. Then the good jobs are grouped
(:func:`hopper_rl.train.engine.group_key`: configs equal but for ``seed`` and the map) into
groups of at most ``max_agents`` and each group is trained by one
:func:`~hopper_rl.train.engine.train_group` call, in this process, one group after another.
Jobs that differ in anything else (agent, replay, frames, ...) are simply other groups.

``resume=true``: jobs whose run directory holds a finished checkpoint are not trained again (their
summary is returned); interrupted or periodically saved ones continue from their checkpoints, in
the group they were trained in; the others start from frame 0. SIGINT/SIGTERM stops every group
at the end of a frame with a resumable checkpoint per job.
"""

import logging
import os
import pickle
import signal
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, JobStatus, configure_log, filter_overrides, run_job, setup_globals
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig, open_dict

log = logging.getLogger(__name__)

FAILED = "failed.json"  # as hopper_rl.run writes it (kept here: this plugin must import light)


@dataclass
class _Prepared:
    ret: JobReturn
    job: Any  # hopper_rl.train.engine.Job, or None when the job failed on bad input
    num: int


class VectorizedLauncher(Launcher):
    def __init__(self, max_agents: int = 128, processes: int = 1) -> None:
        super().__init__()
        if int(max_agents) < 1 or int(processes) < 1:
            raise ValueError(f"hydra.launcher.max_agents and .processes must be >= 1, got {max_agents}, {processes}")
        self.max_agents, self.processes = int(max_agents), int(processes)
        self.config: DictConfig | None = None
        self.hydra_context: HydraContext | None = None
        self.task_function: TaskFunction | None = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        self.config, self.hydra_context, self.task_function = config, hydra_context, task_function

    def _prepare(self, overrides: list[str], idx: int) -> _Prepared:
        """Set the job up as the basic launcher would, checking its inputs in place of training."""
        from hopper_rl.errors import HopperError
        from hopper_rl.train.engine import Job
        from hopper_rl.train.inputs import prepare

        assert self.hydra_context is not None and self.config is not None
        sweep_config = self.hydra_context.config_loader.load_sweep_config(self.config, overrides)
        with open_dict(sweep_config):
            sweep_config.hydra.job.id = idx
            sweep_config.hydra.job.num = idx
        holder: dict[str, Any] = {}

        def check(cfg: DictConfig) -> None:
            hc = HydraConfig.get()
            run_dir = Path(hc.runtime.output_dir)
            name = hc.job.override_dirname or "default"
            (run_dir / FAILED).unlink(missing_ok=True)  # from an earlier try of this sweep
            try:
                holder["job"] = Job(cfg, run_dir, name, prepare(cfg))
            except HopperError as exc:
                _fail(run_dir, idx, list(hc.overrides.task), name, exc)
                holder["job"] = None

        ret = run_job(hydra_context=self.hydra_context, task_function=check, config=sweep_config,
                      job_dir_key="hydra.sweep.dir", job_subdir_key="hydra.sweep.subdir")
        if ret.status != JobStatus.COMPLETED:
            ret.return_value  # noqa: B018 -- re-raises the job's own exception, as Hydra's launchers do
        return _Prepared(ret, holder["job"], idx)

    def launch(self, job_overrides: list[list[str]], initial_job_idx: int) -> list[JobReturn]:
        setup_globals()
        assert self.config is not None
        configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        Path(str(self.config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
        log.info(f"Launching {len(job_overrides)} jobs as vectorised groups")
        prepared = []
        for i, overrides in enumerate(job_overrides):
            idx = initial_job_idx + i
            log.info(f"\t#{idx} : {' '.join(filter_overrides(overrides))}")
            prepared.append(self._prepare(list(overrides), idx))
            configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
        self._train([p for p in prepared if p.job is not None])
        return [p.ret for p in prepared]

    def _train(self, prepared: list[_Prepared]) -> None:
        from hopper_rl.errors import HopperError
        from hopper_rl.train.engine import group_key, job_status, resume_key

        todo: dict[str, list[_Prepared]] = {}
        for p in prepared:
            try:
                summary = job_status(p.job)
            except HopperError as exc:
                _fail(p.job.run_dir, p.num, list(p.ret.overrides or []), p.job.run_name, exc)
                p.ret.return_value = None
                continue
            if summary is not None:
                print(f"resume: job {p.num} ({p.job.run_name}) has finished; not trained again", file=sys.stderr)
                p.ret.return_value = summary
            else:
                # jobs that continue from checkpoints continue in the group they were trained in
                todo.setdefault(group_key(p.job.cfg) + resume_key(p.job), []).append(p)
        # with several processes, one big group is cut into one part per process (an agent's results
        # then equal those of the whole group in distribution, not bit for bit: README, "Reproducibility")
        total = sum(len(g) for g in todo.values())
        size = min(self.max_agents, max(1, -(-total // self.processes)))
        groups: list[list[_Prepared]] = []
        for g in todo.values():
            if resume_key(g[0].job):  # a group continued from its checkpoints stays whole
                groups.append(g)
            else:
                groups.extend(g[i: i + size] for i in range(0, len(g), size))
        for n, group in enumerate(groups, 1):
            print(f"vectorized: group {n}/{len(groups)}: {len(group)} agents (jobs "
                  f"{', '.join(str(p.num) for p in group)})", file=sys.stderr)
        if self.processes == 1 or len(groups) == 1:
            for group in groups:
                self._finish(group, _run_group([p.job for p in group]))
        else:
            self._run_in_processes(groups)

    def _run_in_processes(self, groups: list[list[_Prepared]]) -> None:
        """At most ``processes`` groups at a time, each in a fresh (spawned) process. The workers
        sit in their own process groups and receive SIGINT/SIGTERM from here, once."""
        import multiprocessing as mp
        import queue as queues

        from torchrl.checkpoint import StopOnSignal

        ctx = mp.get_context("spawn")
        queue = ctx.Queue()
        pending, running, forwarded, stopped = list(enumerate(groups)), {}, False, None
        files: dict[int, str] = {}
        with StopOnSignal() as stop:
            while pending or running:
                while pending and len(running) < self.processes and not stop.requested:
                    n, group = pending.pop(0)
                    # the jobs go through a file, not the spawn pipe: CPython's parent blocks for
                    # ever writing a large payload to a child that died while reading it
                    fd, path = tempfile.mkstemp(prefix="vectorized_group_", suffix=".pkl")
                    with os.fdopen(fd, "wb") as f:
                        pickle.dump([p.job for p in group], f)
                    proc = ctx.Process(target=_worker, args=(path, n, queue))
                    proc.start()
                    running[n], files[n] = proc, path
                if stop.requested and not forwarded:
                    for proc in running.values():
                        os.kill(proc.pid, getattr(signal, str(stop.signal_name)))
                    forwarded, pending = True, []
                    stopped = ("interrupted", 128 + getattr(signal, str(stop.signal_name)),
                               f"interrupted by {stop.signal_name}")
                try:
                    n, outcome = queue.get(timeout=0.5)
                except queues.Empty:  # check the workers and the signals again
                    for n, proc in list(running.items()):
                        if not proc.is_alive() and proc.exitcode != 0:  # died without a result
                            running.pop(n)
                            if stopped is None:  # a crash, not a signal from here
                                self._finish(groups[n], ("error", f"worker process exited with status {proc.exitcode}"))
                    continue
                running.pop(n).join()
                if outcome[0] == "interrupted":
                    stopped = stopped or outcome
                else:
                    self._finish(groups[n], outcome)
        for path in files.values():  # normally removed by the worker once read
            Path(path).unlink(missing_ok=True)
        if stopped is not None:  # after every worker has ended: finished groups kept their outputs
            self._finish([], stopped)

    def _finish(self, group: list[_Prepared], outcome: tuple) -> None:
        from hopper_rl.errors import HopperError
        from hopper_rl.train.report import format_summary

        kind = outcome[0]
        if kind == "error":  # a setting the engine does not run: every job of the group failed
            for p in group:
                _fail(p.job.run_dir, p.num, list(p.ret.overrides or []), p.job.run_name, HopperError(outcome[1]))
                p.ret.return_value = None
        elif kind == "interrupted":
            where = f"hydra.sweep.dir={self.config.hydra.sweep.dir}" if self.config else "the same sweep dir"
            print(f"interrupted: {outcome[2]}; to continue, run the same command with {where} resume=true "
                  f"(finished jobs are kept, interrupted ones continue from their checkpoints)", file=sys.stderr)
            sys.exit(outcome[1])
        else:
            for p, summary in zip(group, outcome[1], strict=True):
                p.ret.return_value = summary
                progress = bool(p.job.cfg.progress)
                print(format_summary(summary, p.job.run_dir), file=sys.stderr if progress else sys.stdout)


def _run_group(jobs: list) -> tuple:
    """Train one group here: ``("ok", summaries)``, ``("error", message)`` or
    ``("interrupted", exit status, message)``."""
    import torch

    from hopper_rl.errors import HopperError
    from hopper_rl.train.engine import TrainingInterrupted, train_group

    torch.set_num_threads(int(jobs[0].cfg.threads))
    try:
        return "ok", train_group(jobs)
    except HopperError as exc:
        return "error", str(exc)
    except TrainingInterrupted as exc:
        return "interrupted", exc.exit_code, str(exc)
    except KeyboardInterrupt:  # a second signal: stop at once
        return "interrupted", 128 + signal.SIGINT, "interrupted"


def _worker(path: str, n: int, queue: Any) -> None:
    os.setpgrp()  # a terminal's Ctrl-C reaches the launcher only; it forwards the signal once
    # until training installs its own handlers, SIGTERM ends the worker like the launcher's
    signal.signal(signal.SIGTERM, lambda signum, _frame: sys.exit(128 + signum))
    try:
        with open(path, "rb") as f:
            jobs = pickle.load(f)
    finally:
        os.unlink(path)
    queue.put((n, _run_group(jobs)))


def _fail(run_dir: Path, num: int, overrides: list[str], name: str, exc: Exception) -> None:
    """What ``hopper_rl.run`` does for a sweep job with bad input: failed.json and one line."""
    from hopper_rl.jsonfile import write_json

    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(run_dir / FAILED, {"error": str(exc), "job": num, "overrides": overrides})
    print(f"error: job {num} ({name}): {exc}", file=sys.stderr)
