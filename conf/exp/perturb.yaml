# @package _global_
# §4.2.2 / Table 3: terrain B with terrain.perturb.percent % of its 900 cells (1 %: 9) changed by
# +-1 level (cells marked in Fig. 21), 4 % unless set:
#   python -m hopper_rl.run +exp=perturb terrain.perturb.percent=2     # = +exp=perturb2pct
# The perturbation seed is fixed at 2020, so every run of these experiments sees the same cells and
# signs. NOT the same map as `+exp=terrainB terrain.perturb.percent=4`: that keeps terrain B's seed 0
# and draws other cells (tests/test_exp_names.py). +exp=perturb1pct .. perturb4pct name the percent.
defaults:
  - /budget: paper
  - override /terrain: B
  - override /agent: double_dueling   # the paper's agent (Table 2), with the default prioritized replay

terrain:
  perturb: {percent: 4, seed: 2020}
