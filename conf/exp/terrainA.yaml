# @package _global_
# §4.2: continuous hypothetical terrain A (Figs. 14-16), start [1.5, 1.5] -> target [25.5, 27.5].
#   python -m hopper_rl.run +exp=terrainA
defaults:
  - override /terrain: A
  - override /agent: double_dueling   # the paper's agent (Table 2), with the default prioritized replay

terrain:
  start: [1, 1]
  goal: [25, 27]
  perturb: {percent: 0, seed: 0}

# Frame budget: the paper's first successes came at 110k-180k frames (Table 3); 200k covers them
# (~17 min at the faithful agent's ~200 frames/s on 2 cores). Raise it with collector.total_frames=...
collector:
  total_frames: 200000
