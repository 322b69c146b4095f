# @package _global_
# 243 Ida: a rough southern window (39 % of neighbouring cells a hazard apart) with a winding
# 90-step optimal route, found by `python -m hopper_rl.sites sites.bodies=[ida]`.
#   python -m hopper_rl.run +exp=body_ida          (models: make bodies)
defaults:
  - override /terrain: body
  - override /agent: fast

terrain:
  body: ida
  site: [-60, -60]
  window: 6000
  l: 200
  start: [2, 12]
  goal: [5, 21]
