# @package _global_
# The candidate that became +preset=repaired (issue 22 §4), kept so that its tables can be rerun:
# +preset=repaired with the target copied every 1 000 updates instead of 500. At the bar (session 17,
# 10 seeds x 200 000 frames) it was min-energy optimal on terrainB in 10 of 10 seeds, on discrete in
# 10 of 10 and on perturb4pct in 7 of 10, short of the bar (experiments/repaired/README.md, "The bar,
# begun"); with 500 (session 18's `t500`) perturb4pct is 10 of 10, and that is +preset=repaired.
# Its history (p8-p26: the Fourier candidate, γ 0.98 then 0.99): experiments/repaired/README.md.
#   python -m hopper_rl.run +exp=terrainB +preset=repaired_candidate
defaults:
  - repaired
  - _self_

agent:
  target_update_interval: 1000
