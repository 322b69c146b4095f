# @package _global_
# §4.1: the discrete plateau map (Fig. 9), start [2.5, 27.5] -> target [26.5, 3.5] (cells [2,27]
# -> [26,3]).
# Selects the map (start and goal live in conf/terrain/discrete.yaml), the paper's agent (Table 2,
# with the default prioritized replay) and the paper's frame budget; agent=... / replay=... /
# collector.total_frames=... on the command line still win (e.g. +exp=discrete agent=tabular).
#   python -m hopper_rl.run +exp=discrete
defaults:
  - /budget: paper
  - override /terrain: discrete
  - override /agent: double_dueling
