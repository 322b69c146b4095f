# A level map from a file: CSV (integers, comma-separated; line i is row y = i) or .npy.
#   terrain=file terrain.path=map.csv terrain.start=[x,y] terrain.goal=[x,y]
defaults:
  - /hopper_schema/terrain/file@_here_   # the typed schema of these keys (hopper_rl/schema.py)
  - _self_

_target_: hopper_rl.terrain.from_file
path: null
start: null
goal: null
perturb: {percent: 0, seed: 0}
