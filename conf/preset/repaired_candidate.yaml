# @package _global_
# A candidate for the paper's agent, repaired (issue 22 §4), NOT the repaired agent: the Fourier
# candidate with its step size annealed to zero and a replay memory of every frame
# (experiments/repaired/README.md, "The Fourier candidate", trials p8-p26). With γ 0.99 (since
# session 16; p25, p26: 1 seed per experiment x 200 000 frames) its final greedy path was
# min-energy optimal on all seven experiments and on generated 10; with γ 0.98 (p14-p18) in 15 of
# 16 jobs. γ 0.99's optimum is the min-energy route on the seven experiments and on 197 of the
# first 200 generated maps (not 9, 68, 100; γ 0.98's on 190; experiments/repaired/objectives.md);
# γ 0.995 is exact on 199 but learned later (p21b-p23: 4 of the 7 experiments; p24, target period
# 250: 4 of 4 on the B family, first optimal at 127 000-187 000 frames). Not on maps whose
# min energy x 10 rivals the goal of 10 (generated 100, the real bodies: objectives.md), where its
# optimum never sets out. The bar, begun (session 17: 10 seeds x 200 000 frames): min-energy optimal
# on terrainB in 10 of 10 seeds, on discrete in 10 of 10, on perturb4pct in 7 of 10 (misses the bar;
# experiments/repaired/README.md, "The bar, begun"). With the target copied every 500 updates
# instead (`agent.target_update_interval=500`, session 18's `t500`) perturb4pct is 10 of 10; kept at
# 1 000 here until the other six experiments are run with 500.
# `+preset=repaired` is kept for a configuration that passes it (>= 9 of 10 seeds min-energy
# optimal on each of the seven experiments). The paper's family is kept: Double DQN +
# dueling head + PER as Table 2 (+exp=...), an MLP on the paper's `vertices` observation, one
# rover, no Q table, env.reward untouched (it scores the energy).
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
  #    10, hazard -5, γ 0.99 (contracting: at γ = 1 TD errors held looping values up and no greedy
  #    path reached the goal; 0.99 is exact on more maps than 0.98 and, unlike 0.995, contracts
  #    enough over the run's 200 target periods)
  gamma: 0.99
  learning_reward: {move_scale: 10.0, step_cost: 0.0, goal: 10.0, hazard: -5.0}
  # 3. an optimiser that does not diverge at these values: Adam 5e-4, target copy every 1000
  #    updates, minibatch 64; ε 1 -> 0.1 over 30 000 updates (not 3 600)
  optimizer: adam
  lr: 0.0005
  # 3b. the step size annealed linearly to 0 over the run (one update per frame): with a constant step
  #    B's greedy path found the optimum and lost it again (p4-p6); annealed, it holds (p8)
  lr_end: 0.0
  lr_anneal_steps: ${collector.total_frames}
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

replay:
  # 5. a replay memory that keeps every frame of the run (Table 2: 20 000). With 20 000 the annealed
  #    step fits the start's values to the last tenth of the run, a window that keeps moving;
  #    perturb4pct's route, whose first decisions differ by 0.01-0.03, converged in 1 of 4 seeds
  #    with it and in 4 of 4 with every frame kept (p14, p15)
  size: ${collector.total_frames}
