# @package _global_
# Comet 67P's neck (Hapi): the window over the saddle between the two lobes, where the surface is
# closest to the centre of mass (414 m along the site's ray; the lobes rise ~1 km on either side).
#   python -m hopper_rl.run +exp=body_67P_neck          (models: make bodies)
defaults:
  - override /terrain: body
  - override /agent: fast             # the best learning agent here; the oracle scores it

terrain:
  body: 67P
  site: [72, -40]
  window: 1500
  l: 50
  start: [4, 29]
  goal: [18, 9]
