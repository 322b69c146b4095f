# @package _global_
# §4.2: continuous hypothetical terrain B (Figs. 14, 15, 17), start [4.5, 27.5] -> target [23.5, 3.5].
#   python -m hopper_rl.run +exp=terrainB
defaults:
  - override /terrain: B
  - override /agent: double_dueling   # the paper's agent (Table 2), with the default prioritized replay

terrain:
  start: [4, 27]
  goal: [23, 3]
  perturb: {percent: 0, seed: 0}

# Frame budget: the paper's first successes came at 110k-180k frames (Table 3); 200k covers them
# (~17 min at the faithful agent's ~200 frames/s on 2 cores). Raise it with collector.total_frames=...
collector:
  total_frames: 200000
