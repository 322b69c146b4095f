# @package _global_
# §4.1 on a discrete map with the paper's Fig. 9 character (conf/terrain/discrete_paper.yaml):
# plenty of cells below sea level, hazards along the way, a 48-step min-energy route through the
# interior. Start [2.5, 27.5] -> target [26.5, 3.5].
# Selects the map (start and goal live in conf/terrain/discrete_paper.yaml), the paper's agent (Table 2,
# with the default prioritized replay) and the paper's frame budget; agent=... / replay=... /
# collector.total_frames=... on the command line still win (e.g. +exp=discrete_paper agent=tabular).
#   python -m hopper_rl.run +exp=discrete_paper
defaults:
  - /budget: paper
  - override /terrain: discrete_paper
  - override /agent: double_dueling
