# python -m hopper_rl.plan: the run config tree, printing JSON only (no run directory, no logs).
defaults:
  - config
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: disabled
  - _self_

hydra:
  output_subdir: null
  run:
    dir: .
