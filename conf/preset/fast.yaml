# @package _global_
# The fast configuration's experiment-level settings (everything but the agent's own keys):
# 256 rovers from random start cells (exploring starts) on the cell index, episodes capped at 100
# steps, a large uniform replay memory, and a stop once the greedy path and the start's value have
# been stable for 3 evaluations. `agent=fast` pulls this preset in (conf/agent/fast.yaml), so it
# means the whole configuration, as it always has; `+preset=fast` applies it to another agent.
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
  stop_when_stable: 3
  value_tol: 0.001
