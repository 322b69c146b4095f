# Deprecated alias of agent=tabular (its name until issue 23: "fast" read as "the fast engine").
# It composes to exactly agent=tabular's config (agent.name included) and prints a one-line
# deprecation warning (hopper_rl.config.DEPRECATED_OPTIONS); removed in the release after next.
defaults:
  - tabular
  - _self_
