# §4.2: continuous hypothetical surface A (Fig. 14 left), converted by §2.1 with bouncing height l.
defaults:
  - /hopper_schema/terrain/surface@_here_   # the typed schema of these keys (hopper_rl/schema.py)
  - _self_

_target_: hopper_rl.terrain.surface_a
height: 30
width: 30
start: [1, 1]
goal: [25, 27]
l: 0.3
scale: 1.0
perturb: {percent: 0, seed: 0}
