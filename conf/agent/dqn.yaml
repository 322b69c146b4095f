# The paper's DQN (§3.2, Table 2). double / dueling variants compose this file.
name: dqn
double: false             # Double DQN target (Eq. 13)
dueling: false            # dueling head Q = V + A - mean(A) (Eq. 14-15)
gamma: 0.9
hidden: [15, 15]          # fully connected layers of 15 ReLU units
activation: relu
loss: l2
optimizer: rmsprop
lr: 0.0025
batch_size: 32
eps_init: 1.0             # exploration probability, annealed linearly ...
eps_end: 0.1              # ... to this ...
eps_anneal_steps: 3600    # ... over this many learning steps (0.9 / 0.00025, §4.2.1)
target_update_interval: 300   # copy the evaluation net into the target net every N learning steps
learning_starts: 200      # frames collected before the first learning step
updates_per_batch: 1      # learning steps per collected batch (batch = env.num_envs frames)
n_step: 1
