# @package _global_
# §4.2: continuous hypothetical terrain B (Figs. 14, 15, 17), start [4.5, 27.5] -> target [23.5, 3.5].
# Selects the map (start and goal live in conf/terrain/B.yaml), the paper's agent (Table 2,
# with the default prioritized replay) and the paper's frame budget; agent=... / replay=... /
# collector.total_frames=... on the command line still win (e.g. +exp=terrainB agent=tabular).
#   python -m hopper_rl.run +exp=terrainB
defaults:
  - /budget: paper
  - override /terrain: B
  - override /agent: double_dueling
