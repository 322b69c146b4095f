# @package _global_
# The tutorial reading (issue 22 §2): Table 2's parameter names (e_greedy_increment,
# replace_target_iter, memory_size, reward_decay) are those of MorvanZhou's public TensorFlow DQN
# tutorial, github.com/MorvanZhou/Reinforcement-learning-with-tensorflow at commit
# 93e333484be0e262d28b65507b6a1d002424a056, contents/5_Deep_Q_Network/{RL_brain.py, run_this.py,
# maze_env.py} and contents/5.2_Prioritized_Replay_DQN/RL_brain.py. This preset takes from that code
# every choice Table 2 leaves open; Table 2's own values (γ 0.9, lr 0.0025, batch 32, memory 20 000,
# target copy every 300 learning steps, ε 1 -> 0.1 by 0.00025 per learning step) and the paper's
# agent (+exp=...: Double + Dueling + PER, 15-unit layers) stay. Each choice, with file:line
# citations and what this preset does not reproduce: experiments/screens/tutorial.md.
#   python -m hopper_rl.run +exp=terrainB +preset=tutorial
agent:
  learn_every: 5            # run_this.py: `if (step > 200) and (step % 5 == 0): RL.learn()`
  learning_starts: 200
  eps_anneal_per: update    # RL_brain.py: ε (there the greedy probability) stepped at the end of learn()
  weight_init: tutorial     # tf.random_normal_initializer(0., 0.3), tf.constant_initializer(0.1)
  terminal_mask: false      # q_target = reward + gamma * max(q_next): no done flag is even stored
  optimizer: rmsprop_tf1    # tf.train.RMSPropOptimizer(lr): TF1's decay 0.9, epsilon 1e-10 inside the root, ms from 1

replay:                     # 5.2's Memory: epsilon 0.01, alpha 0.6, beta 0.4 (+0.001 per sample() up to 1), abs_err_upper 1
  eps: 0.01
  alpha: 0.6
  beta: 0.4
  beta_end: 1.0
  beta_increment: 0.001
  priority_clip: 1.0
  new_priority: tree        # Memory.store: max(p) over the tree's leaves
  sampling: segments        # Memory.sample: one draw in each of n equal segments of the total priority (Eq. 17)

env:
  observation: relative     # maze_env.py: (agent's corner - target's corner) / (MAZE_H * UNIT)
