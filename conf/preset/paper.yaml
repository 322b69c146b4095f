# @package _global_
# The paper preset: the closest reading of the paper's open choices found by the screening
# (experiments/protocol/screening.md; issue 11 §2), NOT a reproduction of its indicators.
#   python -m hopper_rl.run +exp=terrainB +preset=paper
# Screened on terrain B, 3 seeds x 200 000 frames each, one reading at a time from today's defaults
# (the observation, the learning cadence, the episode cap, moves off the map, segment sampling,
# slip) and combinations: no reading came close to the paper's indicators (first success after
# 110k-180k frames in every run, a path converged after 4 000-8 000 episodes). The closest was moves
# off the map as hazards (terminal, -5): first success in 2 of 3 seeds (one of them, 162 062 frames,
# inside the paper's window), 2 205 +- 454 episodes in 200k frames (the paper's thousands, against
# ~300 with the defaults), but no greedy path reaching the target (0 of 3). Segment sampling
# (replay.sampling=segments) found the target in 3 of 3 seeds but kept ~300 episodes; hazard +
# segments together: 1 of 3 seeds, 1 964 episodes, no greedy path reaching the target.
# 10 seeds (experiments/protocol/preset_paper_10seeds.md): first success 8/10 (defaults 4/10), 3/10
# inside the paper's window, ~2 200 episodes, greedy path reaching the target 0/10.
# Everything else stays Table 2's agent and the defaults (conf/config.yaml, conf/agent/dqn.yaml).
env:
  off_map: hazard
