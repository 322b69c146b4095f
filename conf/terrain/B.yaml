# §4.2: continuous hypothetical surface B (Fig. 14 right). §4.2.2 perturbs it: perturb.percent=1..4.
defaults:
  - /hopper_schema/terrain/surface@_here_   # the typed schema of these keys (hopper_rl/schema.py)
  - _self_

_target_: hopper_rl.terrain.surface_b
height: 30
width: 30
start: [4, 27]
goal: [23, 3]
l: 0.3
scale: 1.0
perturb: {percent: 0, seed: 0}
