# @package _global_
# The paper's agent, repaired (issue 22 §4): the smallest change to the paper's family found under
# which the final greedy path is min-energy optimal in >= 9 of 10 seeds on each of the seven
# experiments within 200 000 frames (10 seeds x 200 000 frames per experiment, sessions 17-20:
# experiments/repaired/README.md, "`+preset=repaired`: the bar on all seven"). The paper's family is
# kept: Double DQN + dueling head + PER as Table 2 (+exp=...), an MLP on the paper's `vertices`
# observation, one rover, no Q table, env.reward untouched (it scores the energy); nothing from the
# oracle enters training. One setting for every map. Its objective's optimum is the min-energy
# route on the seven experiments and on 197 of the first 200 generated maps, not on maps whose
# min energy x 10 rivals the goal of 10 (the real bodies: experiments/repaired/objectives.md).
# What changes, and why (experiments/mechanism/README.md §5):
#   python -m hopper_rl.run +exp=terrainB +preset=repaired
agent:
  # 1. the network can represent Q*: a fixed Fourier-feature encoding of the 8 coordinates
  #    (sin/cos at 2^0..2^5 π) in front of 2 x 256 ReLU layers. Without it no MLP up to 2 x 256
  #    fits Q* to a goal-reaching greedy path; with it every fit is min-energy optimal on all seven maps
  fourier_octaves: 6
  hidden: [256, 256]
  # 2. what it learns from has the min-energy route as its optimum (the oracle's check on all seven
  #    experiments) with action gaps it can resolve: move rewards x10 (a roll 0.5, a hop 1.0), goal
  #    10, hazard -5, γ 0.99 (contracting: at γ = 1 TD errors held looping values up and no greedy
  #    path reached the goal; 0.99 is exact on more maps than 0.98 and, unlike 0.995, contracts
  #    enough over the run's target periods)
  gamma: 0.99
  learning_reward: {move_scale: 10.0, step_cost: 0.0, goal: 10.0, hazard: -5.0}
  # 3. an optimiser that does not diverge at these values: Adam 5e-4, minibatch 64; ε 1 -> 0.1 over
  #    30 000 updates (not 3 600)
  optimizer: adam
  lr: 0.0005
  # 3b. the step size annealed linearly to 0 over the run (one update per frame): with a constant step
  #    B's greedy path found the optimum and lost it again (p4-p6); annealed, it holds (p8)
  lr_end: 0.0
  lr_anneal_steps: ${collector.total_frames}
  # 3c. the target copied every 500 updates (Table 2: 300 learning steps of 5 frames; the candidate's
  #    1 000): the goal's value reaches the start of a 49-55-move route only through successive
  #    copies, and 500 gives a 200 000-frame run 400 of them. With 1 000, perturb4pct was 7 of 10
  #    (its route, whose first decisions differ by 0.01-0.03, still flipping when the step reached 0)
  target_update_interval: 500
  batch_size: 64
  eps_anneal_steps: 30000

env:
  # 4. exploring starts: every training episode from a random cell, at most 100 moves (one rover
  #    still). From B's fixed start no training episode reached the goal in 107 000 frames
  start_mode: random
  max_steps: 100

eval:
  max_steps: 1000           # the greedy path is still followed up to 1000 moves from the map's start

replay:
  # 5. a replay memory that keeps every frame of the run (Table 2: 20 000). With 20 000 the annealed
  #    step fits the start's values to the last tenth of the run, a window that keeps moving;
  #    perturb4pct's route converged in 1 of 4 seeds with it and in 4 of 4 with every frame kept (p14, p15)
  size: ${collector.total_frames}
