# @package _global_
# §4.1: the discrete plateau map (Fig. 9), start [2.5, 27.5] -> target [26.5, 3.5] (cells [2,27] -> [26,3]).
# The paper's agent (Double DQN + dueling head + prioritized replay, Table 2) is forced here;
# agent=... / replay=... on the command line still win (e.g. +exp=discrete agent=fast).
#   python -m hopper_rl.run +exp=discrete
defaults:
  - override /terrain: discrete
  - override /agent: double_dueling

terrain:
  start: [2, 27]
  goal: [26, 3]
  perturb: {percent: 0, seed: 0}

# Frame budget: the paper's first successes came at 110k-180k frames (Table 3); 200k covers them
# (~17 min at the faithful agent's ~200 frames/s on 2 cores). Raise it with collector.total_frames=...
collector:
  total_frames: 200000
