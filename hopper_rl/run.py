"""``python -m hopper_rl.run``: train one agent (or a sweep with ``-m``) on one terrain.

    python -m hopper_rl.run                                   # default: paper agent on discrete
    python -m hopper_rl.run +exp=perturb4pct                  # a paper experiment
    python -m hopper_rl.run terrain=file terrain.path=map.csv terrain.start=[0,0] terrain.goal=[9,9]
    python -m hopper_rl.run -m agent=dqn,double seed=0,1,2    # a multirun sweep
    python -m hopper_rl.run <same overrides> hydra.run.dir=DIR resume=true   # continue an interrupted run

Writes into the Hydra run directory: ``.hydra/`` (the composed config), ``episodes.csv``,
``evals.csv``, ``checkpoint.pt``, ``recording.rrd`` and ``summary.json``.

Exit status: 0 done; 2 bad input (one ``error: ...`` line, nothing written but ``.hydra/``);
130 / 143 interrupted by SIGINT / SIGTERM (a resumable checkpoint was written). In a sweep a job
with bad input does not stop the others: it writes ``failed.json`` in its directory, and the sweep
exits 2 at the end.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig

from hopper_rl.cli import continue_hint
from hopper_rl.errors import EXIT_BAD_INPUT, HopperError, exit_on_error
from hopper_rl.jsonfile import write_json

# torch and the training loop are imported only once the inputs are checked (see main): 4-5 s
# of imports would otherwise come before every one-line error. This module stays light for
# another reason too: Hydra imports it for SweepReport in every entry point (plan included).

FAILED = "failed.json"
INTERRUPTED = "interrupted.json"  # a sweep job in its own cluster process, stopped with a checkpoint


def _exit_on_sigterm(signum: int, _frame: object) -> None:
    # SIGTERM (a cluster's pre-emption, `timeout`) becomes a normal exit, so the recorder's atexit
    # hook finishes the .rrd file and open CSV logs are flushed, as they are on Ctrl-C. During
    # training the loop's own handler replaces this one and stops with a checkpoint.
    sys.exit(128 + signum)


class SweepReport(Callback):
    """At the end of a sweep, report the jobs that failed on bad input and exit 2 if any did.

    Found through their ``failed.json`` files, so it works for any launcher (joblib's jobs run in
    other processes)."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(str(config.hydra.sweep.dir))
        failed = sorted(sweep_dir.rglob(FAILED))
        interrupted = sorted(sweep_dir.rglob(INTERRUPTED))
        if interrupted:
            where = ", ".join(str(p.parent) for p in interrupted)
            print(f"interrupted: {len(interrupted)} sweep job(s) stopped with a resumable checkpoint ({where}); "
                  f"to continue, run the same command with hydra.sweep.dir={sweep_dir} resume=true", file=sys.stderr)
        if failed:
            where = ", ".join(str(p.parent) for p in failed)
            print(f"error: {len(failed)} sweep job(s) failed on bad input (see {FAILED} in {where})", file=sys.stderr)
            sys.exit(EXIT_BAD_INPUT)
        if interrupted:
            sys.exit(128 + signal.SIGTERM)


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
@exit_on_error
def main(cfg: DictConfig) -> dict | None:
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    run_name = hc.job.override_dirname or "default"
    multirun = hc.mode == RunMode.MULTIRUN
    if multirun and os.environ.get("HOPPER_SWEEP_PROGRESS") == "1":
        cfg.progress = False  # the sweep's one bar (hopper_rl/sweep_progress.py) stands for every job's own
    if multirun:
        (run_dir / FAILED).unlink(missing_ok=True)  # from an earlier try of this sweep
        (run_dir / INTERRUPTED).unlink(missing_ok=True)
    try:
        from hopper_rl.train.inputs import prepare

        inputs = prepare(cfg)
        import torch

        from hopper_rl.train.engine import TrainingInterrupted, train
        from hopper_rl.train.report import format_summary

        torch.set_num_threads(int(cfg.threads))
        try:
            # the one training engine (hopper_rl.train.engine): a run is a group of one
            summary = train(cfg, run_dir, run_name, inputs)
        except TrainingInterrupted as exc:
            print(f"interrupted: {exc}; {continue_hint(hc, run_dir)}", file=sys.stderr)
            if multirun and os.environ.get("SUBMITIT_FOLDER"):
                # A job in a process of its own on a cluster (submitit: Slurm or local), pre-empted
                # alone (`scancel --signal=TERM`): the other jobs run on regardless. Ending normally
                # lets the sweep finish (without a result file the driver cannot tell that the job
                # ended when Slurm has no accounting database); SweepReport then says to resume.
                write_json(run_dir / INTERRUPTED, {"signal": signal.Signals(exc.signum).name, "frames": exc.frames,
                                                    "total_frames": exc.total_frames, "job": hc.job.num,
                                                    "overrides": list(hc.overrides.task)})
                return None
            sys.exit(exc.exit_code)  # in a sweep this ends the sweep too: the later jobs wait for the resume
    except HopperError as exc:
        if not multirun:
            raise  # exit_on_error: one line, exit 2
        # Exiting would end the whole sweep (Hydra's launchers stop at a SystemExit); record the
        # failure, say so, and let the other jobs run. SweepReport sets the exit status.
        write_json(run_dir / FAILED, {"error": str(exc), "job": hc.job.num, "overrides": list(hc.overrides.task)})
        print(f"error: job {hc.job.num} ({run_name}): {exc}", file=sys.stderr)
        return None
    except KeyboardInterrupt:  # before training started (or a second Ctrl-C): nothing to save
        print("interrupted", file=sys.stderr)
        sys.exit(128 + signal.SIGINT)
    print(format_summary(summary, run_dir), file=sys.stderr if cfg.progress else sys.stdout)
    return summary


if __name__ == "__main__":
    from hopper_rl.cli import run_entry

    try:
        run_entry(main)
    except KeyboardInterrupt:  # during Hydra's start-up, before main's own handling
        print("interrupted", file=sys.stderr)
        sys.exit(128 + signal.SIGINT)
