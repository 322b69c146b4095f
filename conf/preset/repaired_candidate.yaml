# @package _global_
# A candidate for the paper's agent, repaired (issue 22 §4), NOT the repaired agent: tried on 2 seeds x
# discrete and terrainB x 200 000 frames (experiments/repaired/README.md, "The Fourier candidate"),
# its final greedy path is min-energy optimal on discrete in 2 of 2 seeds and on B in 0 of 2 (B's was
# optimal at 5 and 13 of its last 50 evaluations: found, then lost). Not confirmed on the full
# protocol; `+preset=repaired` is kept for a configuration that passes it. The paper's family is
# kept: Double DQN + dueling head + PER as Table 2 (+exp=...), an MLP on the paper's `vertices`
# observation, one rover, no Q table, env.reward untouched (it scores the energy).
# What changes, and why (experiments/mechanism/README.md §5):
#   python -m hopper_rl.run +exp=terrainB +preset=repaired_candidate
agent:
  # 1. the network can represent Q*: a fixed Fourier-feature encoding of the 8 coordinates
  #    (sin/cos at 2^0..2^5 π) in front of 2 x 256 ReLU layers. Without it no MLP up to 2 x 256
  #    fits Q* to a goal-reaching greedy path; with it every fit is min-energy optimal on all seven maps
  fourier_octaves: 6
  hidden: [256, 256]
  # 2. what it learns from has the min-energy route as its optimum (the oracle's check on all seven
  #    experiments) with action gaps it can resolve: move rewards x10 (a roll 0.5, a hop 1.0), goal
  #    10, hazard -5, γ 0.98 (contracting: at γ = 1 TD errors held looping values up and no greedy
  #    path reached the goal)
  gamma: 0.98
  learning_reward: {move_scale: 10.0, step_cost: 0.0, goal: 10.0, hazard: -5.0}
  # 3. an optimiser that does not diverge at these values: Adam 5e-4, target copy every 1000
  #    updates, minibatch 64; ε 1 -> 0.1 over 30 000 updates (not 3 600)
  optimizer: adam
  lr: 0.0005
  target_update_interval: 1000
  batch_size: 64
  eps_anneal_steps: 30000

env:
  # 4. exploring starts: every training episode from a random cell, at most 100 moves (one rover
  #    still). From B's fixed start no training episode reached the goal in 107 000 frames
  start_mode: random
  max_steps: 100

eval:
  max_steps: 1000           # the greedy path is still followed up to 1000 moves from the map's start
