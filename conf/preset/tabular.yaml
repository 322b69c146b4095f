# @package _global_
# The tabular agent's experiment-level settings (everything but the agent's own keys):
# 256 rovers from random start cells (exploring starts) on the cell index, episodes capped at 100
# steps, a large uniform replay memory, and a stop once the Q table is a Bellman fixed point over
# every move that could still matter on a path from the start (hopper_rl/train/stopping.py: sound,
# unlike a path that merely stayed put). `agent=tabular` pulls this preset in (conf/agent/tabular.yaml), so it
# means the whole configuration; `+preset=tabular` applies it to another agent (`+preset=fast`:
# the deprecated old name, conf/preset/fast.yaml).
defaults:
  - override /replay: uniform

replay:
  size: 500000              # every transition seen stays available: rare ones carry the better routes

env:
  num_envs: 256
  start_mode: random
  observation: index
  max_steps: 100

collector:
  total_frames: 1048576    # a cap; the stopping rule ends it sooner

eval:
  every_frames: 16384      # 64 collected batches, 512 learning steps
  stop_rule: fixed_point   # stop when no untried move could beat the start's value and Q is a fixed point ...
  value_tol: 0.001         # ... within this Bellman residual (learning-reward units: a roll costs 1)
  max_steps: 0             # greedy paths are not cut at the 100-step training episodes (maps up to 40 x 40)
