# python -m hopper_rl.evaluate checkpoint=RUN_DIR/checkpoint.pt [terrain=... overrides]
# Rolls out the checkpoint's greedy policy. Without terrain overrides it uses the terrain the
# checkpoint was trained on; with them, the composed terrain (a pre-trained policy on a new map).
defaults:
  - config
  - override hopper_schema/top@_here_: evaluate   # the top level's schema, with this command's own keys
  - override hopper_schema@checkpoint: null   # here `checkpoint` is a path, not the run's checkpoint settings
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: disabled
  - _self_

checkpoint: null     # RUN_DIR/checkpoint.pt, a planner checkpoint, or `pretrained` (checkpoints/pretrained.pt)
recording: null      # planner checkpoints: PATH.rrd, a Rerun recording of the rollout
slip: null           # score the greedy policy under this slip (Eq. 3); null: the checkpoint's env.slip
slip_episodes: 2000  # Monte-Carlo rollouts for that score

hydra:
  output_subdir: null
  run:
    dir: .
