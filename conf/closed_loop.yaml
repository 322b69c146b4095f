# python -m hopper_rl.closed_loop: the believed map is `terrain`; the true ground is it perturbed
# (truth.percent, seeds truth.seed ..) or truth.path; open-loop oracle vs replanning oracle vs the
# pre-trained planner fed its sensed map. Prints JSON.
defaults:
  - config
  - override hopper_schema/top@_here_: closed_loop   # the top level's schema, with this command's own keys
  - override hopper_schema@checkpoint: null   # here `checkpoint` is a path, not the run's checkpoint settings
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: disabled
  - _self_

checkpoint: pretrained     # a planner checkpoint (python -m hopper_rl.pretrain), or `pretrained`
sense_radius: 2            # cells (Euclidean) whose true level the rover senses where it stands
episodes: 20               # truth seeds truth.seed .. truth.seed + episodes - 1
truth:
  percent: 4               # % of cells changed by +-1 level
  seed: 0
  path: null               # or a level-map file holding the true ground (same size)
recording: null            # PATH.rrd: the policy's first episode, step by step

hydra:
  output_subdir: null
  run:
    dir: .
