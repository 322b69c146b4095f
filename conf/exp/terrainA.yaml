# @package _global_
# §4.2: continuous hypothetical terrain A (Figs. 14-16), start [1.5, 1.5] -> target [25.5, 27.5].
# Selects the map (start and goal live in conf/terrain/A.yaml), the paper's agent (Table 2,
# with the default prioritized replay) and the paper's frame budget; agent=... / replay=... /
# collector.total_frames=... on the command line still win (e.g. +exp=terrainA agent=tabular).
#   python -m hopper_rl.run +exp=terrainA
defaults:
  - /budget: paper
  - override /terrain: A
  - override /agent: double_dueling
