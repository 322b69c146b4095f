# A window on a real small body, converted by §2.1 (hopper_rl/terrain/body.py; models: `make bodies`).
#   terrain=body terrain.body=67P terrain.site=[lat,lon] terrain.window=1500 terrain.l=50
# body: 67P | ida | phobos | deimos | gaspra | vesta | moon. window (m, a side) and l (bouncing
# height, m) default per body; start/goal null: the ends of the window's longest route.
defaults:
  - /hopper_schema/terrain/body@_here_   # the typed schema of these keys (hopper_rl/schema.py)
  - _self_

_target_: hopper_rl.terrain.body.body_terrain
body: 67P
site: [0, 0]
window: null
height: 30
width: 30
l: null
start: null
goal: null
gravity: false      # true: walk/roll/hop costs scaled by local surface gravity (polyhedron model)
models: null        # model cache directory; null: $HOPPER_RL_BODIES or ~/.cache/hopper_rl/bodies
perturb: {percent: 0, seed: 0}
