# @package _global_
# 243 Ida: a rough southern window (24 % of neighbouring cell pairs a hazard apart) with a winding
# 99-step optimal route, found by `python -m hopper_rl.sites sites.bodies=[ida]`.
#   python -m hopper_rl.run +exp=body_ida          (models: make bodies)
defaults:
  - override /terrain: body
  - override /agent: tabular

terrain:
  body: ida
  site: [-45, -90]
  window: 6000
  l: 200
  start: [26, 12]
  goal: [29, 0]
