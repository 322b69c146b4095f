# @package _global_
# Phobos, the east rim of Stickney. In Stellarium's model frame Phobos' long axis is y (IAU: x), so
# IAU longitudes shift by 90 degrees: Stickney (IAU 1 N, 49 W) is the ~1 km-deep, ~40-degree-wide
# depression centred near model (0, 40); its raised rim peaks near (0, 60) (tests find it there).
# The window (0, 55), about 45-65 degrees east, spans the rim crest and the inner wall: the route
# runs from outside the rim (start, east) over it into the crater (goal, west).
#   python -m hopper_rl.run +exp=body_phobos_stickney          (models: make bodies)
defaults:
  - override /terrain: body
  - override /agent: tabular

terrain:
  body: phobos
  site: [0, 55]
  window: 4500
  l: 75
  start: [29, 23]
  goal: [0, 0]
