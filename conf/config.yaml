# The one config tree behind every entry point (run, plan, evaluate).
defaults:
  - terrain: discrete
  - agent: double_dueling
  - replay: prioritized
  - _self_

seed: 0
threads: 1          # torch threads; 1 is ~18x faster than 2 for these tiny networks on 2 cores
device: cpu

env:
  num_envs: 1               # rovers stepped together (the paper: 1)
  max_steps: 1000           # episode step cap (truncation, not termination)
  off_map: blocked          # blocked (stay, costs a walk) | hazard (terminal, hazard reward)
  observation: vertices     # vertices (the paper) | onehot | patch
  patch_radius: 2
  start_mode: fixed         # fixed (terrain.start) | random (any cell but the goal)
  reward:
    walk: 0.0
    roll: -0.05
    hop: -0.1
    goal: 10.0
    hazard: -5.0
