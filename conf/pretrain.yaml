# python -m hopper_rl.pretrain: pre-train a planner network over a distribution of terrains,
# supervised by the exact oracle (one-step Bellman backups against its values), then check it
# zero-shot on the held-out test maps. Writes checkpoint.pt, history.csv and summary.json into the
# run directory. checkpoints/pretrained.pt was made by the command in checkpoints/README.md.
defaults:
  - config
  - override hopper_schema/top@_here_: pretrain   # the top level's schema, with this command's own keys
  - _self_

planner:
  arch: vin                 # vin (value iteration to convergence) | conv (dilated conv Q map, the alternative)
  hidden: 32                # vin: edge-MLP width; conv: channels
  dilations: null           # conv only: dilation per 3x3 layer (null: 1,2,4,8,16,1,2,4,8,16,1)

terrains:                   # hopper_rl.terrain.distribution.Distribution
  min_side: 16
  max_side: 40
  families: [discrete, hills, craters, terraces, canyons, walls]
  perturb_probability: 0.3
  perturb_max_percent: 5.0
  min_distance: 8
  seed: 0

train:
  steps: 150                # gradient steps (each a batch of whole maps)
  batch_size: 8             # maps per step
  new_maps_per_step: 4      # fresh training maps drawn (oracle-labelled) per step into the replay memory
  memory: 512               # maps kept in the replay memory (TorchRL LazyTensorStorage)
  lr: 0.02
  value_noise: [0.0, 0.3, 1.0]   # vin: per map, the noise on the values the backup lands on (0: Q* targets)
  reward_jitter: true       # draw walk/roll/hop costs per map (the VIN takes rewards as input); false: env.reward
  max_seconds: 1800         # wall-clock cap
  eval_every: 25            # steps between test-curve points
  eval_maps: 40             # test maps (mixed split) per curve point

test_sets:                  # the held-out test split (disjoint seeds; fingerprints kept out of training)
  mixed: {count: 200, height: null, width: null}
  square30: {count: 200, height: 30, width: 30}
  square40: {count: 200, height: 40, width: 40}

hydra:
  run:
    dir: outputs/pretrain/${now:%Y-%m-%d}/${now:%H-%M-%S}
