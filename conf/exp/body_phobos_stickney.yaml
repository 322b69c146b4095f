# @package _global_
# Phobos, the east rim of Stickney. In Stellarium's model frame Phobos' long axis is y (IAU: x), so
# IAU longitudes shift by 90 degrees: Stickney (IAU 1 N, 49 W) is the ~1 km-deep, ~40-degree-wide
# depression centred near model (0, 40); its raised rim peaks near (0, 60) (tests find it there).
#   python -m hopper_rl.run +exp=body_phobos_stickney          (models: make bodies)
defaults:
  - override /terrain: body
  - override /agent: fast

terrain:
  body: phobos
  site: [0, 58]
  window: 4500
  l: 100
  start: [29, 29]
  goal: [0, 0]
