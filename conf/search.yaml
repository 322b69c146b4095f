# python -m hopper_rl.search: one trial of a search over the paper's agent family (issue 22 §4):
# search.seeds seeds on each map of search.exps, trained as one vectorised group; prints and returns
# its score (hopper_rl/search.py). `-m hydra/sweeper=repaired` runs the Optuna search over it
# (conf/hydra/sweeper/repaired.yaml; the search extra: pip install -e '.[search]').
defaults:
  - config
  - override hopper_schema/top@_here_: search   # the top level's schema, with this command's own keys
  - _self_

search:
  exps: [discrete, terrainB]   # +exp= names; each job gets its map's own experiment settings
  generated: []                # and generated maps: +exp=generated terrain.index=i for each i here
  seeds: 3                     # seeds first_seed .. first_seed + seeds - 1 on every map
  first_seed: 0
  frames: 200000               # collector.total_frames of every job (the paper's budget)
  objective: paper             # what the agent learns from: paper | g1 | g099_goal1 | g1x10 | g098x10 | g0995x10 | g099x10 | g0999x10_goal100 | g0999_goal10 (hopper_rl/search.py OBJECTIVES)
  width: null                  # agent.hidden=[width, width]; null: the agent's own (Table 2: [15, 15])

hydra:
  run:
    dir: outputs/search/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/search/${now:%Y-%m-%d}/${now:%H-%M-%S}
    # a trial's directory: the launch's time, then its number in that launch. Hydra numbers a
    # launch's jobs from 0, so a study continued in the same sweep directory (same
    # hydra.sweeper.storage) would otherwise write its trial 0 over the first launch's trial 0.
    subdir: ${now:%Y%m%d-%H%M%S}-${hydra.job.num}
