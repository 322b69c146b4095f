# @package _global_
# §4.2.2 / Table 3 at 2 %: +exp=perturb (terrain B, perturbation seed 2020) with 18 of its 900 cells changed.
#   python -m hopper_rl.run +exp=perturb2pct
defaults:
  - perturb
  - _self_

terrain:
  perturb: {percent: 2}
