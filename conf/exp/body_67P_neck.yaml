# @package _global_
# Comet 67P's neck (Hapi): the window over the saddle between the two lobes, where the surface is
# closest to the centre of mass (about 415 m; inside the window the lobes rise to 1.9 km from it).
#   python -m hopper_rl.run +exp=body_67P_neck          (models: make bodies)
defaults:
  - override /terrain: body
  - override /agent: tabular           # the best learning agent here; the oracle scores it

terrain:
  body: 67P
  site: [72, -40]
  window: 1500
  l: 50
  start: [29, 20]
  goal: [0, 0]
