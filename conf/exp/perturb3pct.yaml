# @package _global_
# §4.2.2 / Table 3 at 3 %: +exp=perturb (terrain B, perturbation seed 2020) with 27 of its 900 cells changed.
#   python -m hopper_rl.run +exp=perturb3pct
defaults:
  - perturb
  - _self_

terrain:
  perturb: {percent: 3}
