# @package _global_
# §4.1 on a discrete map with the paper's Fig. 9 character (conf/terrain/discrete_paper.yaml):
# plenty of cells below sea level, hazards along the way, a 48-step min-energy route through the
# interior. Start [2.5, 27.5] -> target [26.5, 3.5]. The paper's agent (Table 2) as in +exp=discrete.
#   python -m hopper_rl.run +exp=discrete_paper
defaults:
  - override /terrain: discrete_paper
  - override /agent: double_dueling

terrain:
  start: [2, 27]
  goal: [26, 3]
  perturb: {percent: 0, seed: 0}

collector:
  total_frames: 200000
