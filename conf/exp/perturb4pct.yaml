# @package _global_
# §4.2.2 / Table 3: terrain B with 4 % of its 900 cells (36) changed by +-1 level (cells marked in
# Fig. 21). perturb.seed is fixed, so every run of this experiment sees the same cells and signs.
#   python -m hopper_rl.run +exp=perturb4pct
defaults:
  - override /terrain: B
  - override /agent: double_dueling   # the paper's agent (Table 2), with the default prioritized replay

terrain:
  start: [4, 27]
  goal: [23, 3]
  perturb: {percent: 4, seed: 2020}

# Frame budget: the paper's first successes came at 110k-180k frames (Table 3); 200k covers them
# (~17 min at the faithful agent's ~200 frames/s on 2 cores). Raise it with collector.total_frames=...
collector:
  total_frames: 200000
