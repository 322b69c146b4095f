# §4.1: a discrete plateau map like Fig. 9. Start [2.5, 27.5] -> target [26.5, 3.5] (cell centres).
defaults:
  - /hopper_schema/terrain/discrete@_here_   # the typed schema of these keys (hopper_rl/schema.py)
  - _self_

_target_: hopper_rl.terrain.discrete
height: 30
width: 30
start: [2, 27]
goal: [26, 3]
seed: 9
plateaus: 14
perturb: {percent: 0, seed: 0}
