# python -m hopper_rl.sites: the run config tree with terrain=body, printing JSON lines only.
defaults:
  - config
  - override hopper_schema/top@_here_: sites   # the top level's schema, with this command's own keys
  - override terrain: body
  - override hydra/hydra_logging: disabled
  - override hydra/job_logging: disabled
  - _self_

sites:
  bodies: all         # all | a list, e.g. [67P,phobos]
  lat_step: 15        # degrees between window centres
  lon_step: 30
  min_steps: 30       # list windows whose optimal route has at least this many steps

hydra:
  output_subdir: null
  run:
    dir: .
