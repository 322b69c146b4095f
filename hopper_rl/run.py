"""``python -m hopper_rl.run``: train one agent (or a sweep with ``-m``) on one terrain.

    python -m hopper_rl.run                                   # default: paper agent on discrete
    python -m hopper_rl.run +exp=perturb4pct                  # a paper experiment
    python -m hopper_rl.run terrain=file terrain.path=map.csv terrain.start=[0,0] terrain.goal=[9,9]
    python -m hopper_rl.run -m agent=dqn,double seed=0,1,2    # a multirun sweep

Writes into the Hydra run directory: ``.hydra/`` (the composed config), ``episodes.csv``,
``evals.csv``, ``checkpoint.pt``, ``recording.rrd`` and ``summary.json``.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from hopper_rl.errors import exit_on_error
from hopper_rl.train.loop import train
from hopper_rl.train.report import format_summary


def _exit_on_sigterm(signum: int, _frame: object) -> None:
    # SIGTERM (a cluster's pre-emption, `timeout`) becomes a normal exit, so the recorder's atexit
    # hook finishes the .rrd file and open CSV logs are flushed, as they are on Ctrl-C.
    sys.exit(128 + signum)


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
@exit_on_error
def main(cfg: DictConfig) -> dict:
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    torch.set_num_threads(int(cfg.threads))
    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    run_name = hc.job.override_dirname or "default"
    summary = train(cfg, run_dir, run_name)
    print(format_summary(summary, run_dir), file=sys.stderr if cfg.progress else sys.stdout)
    return summary


if __name__ == "__main__":
    main()
