# @package _global_
# §4.2.2 / Table 3 at 1 %: +exp=perturb (terrain B, perturbation seed 2020) with 9 of its 900 cells changed.
#   python -m hopper_rl.run +exp=perturb1pct
defaults:
  - perturb
  - _self_

terrain:
  perturb: {percent: 1}
