# A discrete plateau map with the paper's Fig. 9 character (hopper_rl.terrain.discrete_paper):
# plateaus and basins (42 % of the cells below sea level), cliffs beside 7 of its route's cells,
# and a min-energy route of 48 steps through the interior (41 walks, 2 rolls, 5 hops, 7 turns).
# Start [2.5, 27.5] -> target [26.5, 3.5] (cell centres), as §4.1. `discrete` (today's map) is unchanged.
defaults:
  - /hopper_schema/terrain/discrete_paper@_here_   # the typed schema of these keys (hopper_rl/schema.py)
  - _self_

_target_: hopper_rl.terrain.discrete_paper
height: 30
width: 30
start: [2, 27]
goal: [26, 3]
seed: 55              # picked among 0-59 for the route properties in the generator's docstring
rectangles: 45        # random rectangles, each -1 (probability `down`) or +1 level
min_side: 4           # rectangle sides, cells
max_side: 10
down: 0.5
perturb: {percent: 0, seed: 0}
