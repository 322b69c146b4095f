# A level map from a file: CSV (integers, comma-separated; line i is row y = i) or .npy.
#   terrain=file terrain.path=map.csv terrain.start=[x,y] terrain.goal=[x,y]
_target_: hopper_rl.terrain.from_file
path: null
start: null
goal: null
perturb: {percent: 0, seed: 0}
