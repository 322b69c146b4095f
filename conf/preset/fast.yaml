# @package _global_
# Deprecated alias of +preset=tabular (its name until issue 23); the same settings, with a one-line
# deprecation warning (hopper_rl.config.DEPRECATED_OPTIONS).
defaults:
  - tabular
  - _self_
