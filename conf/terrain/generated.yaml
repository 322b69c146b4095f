# A map the paper never drew: task `index` of the terrain distribution's held-out test split
# (hopper_rl/terrain/distribution.py: hills, craters, terraces, canyons, walls or plateaus, perturbed
# in 30 % of draws; start and goal drawn at least 8 moves apart, the goal reachable by the oracle).
# Deterministic in (seed, split, index, height, width, family):
#   python -m hopper_rl.run +exp=generated terrain.index=3
#   python -m hopper_rl.run -m +exp=generated terrain.index='range(10)' hydra/launcher=vectorized
defaults:
  - /hopper_schema/terrain/generated@_here_   # the typed schema of these keys (hopper_rl/schema.py)
  - _self_

_target_: hopper_rl.terrain.generated
index: 0
split: test            # test | train (pretrain's training maps come from train)
height: 30
width: 30
family: null           # null: any; or one of discrete, hills, craters, terraces, canyons, walls
seed: 0                # the distribution's seed (pretrain.yaml: terrains.seed)
start: null            # null: drawn with the map; [x, y] replaces it
goal: null
# the oracle decides whether a drawn start/goal pair is usable (the terrain layer sits below it)
accept: {_target_: hopper_rl.oracle.replan.goal_reachable, _partial_: true}
perturb: {percent: 0, seed: 0}
