# The paper's DQN (§3.2, Table 2). double / dueling variants compose this file.
defaults:
  - /hopper_schema/agent/dqn@_here_   # the typed schema of these keys (hopper_rl/schema.py)
  - torchrl: dqn           # agent.torchrl: the TorchRL nodes the learner is built from (conf/agent/torchrl/dqn.yaml)
  - _self_

name: dqn
double: false             # Double DQN target (Eq. 13)
dueling: false            # dueling head Q = V + A - mean(A) (Eq. 14-15)
dueling_form: mean        # mean: TorchRL's Q = V + A - mean(A) | paper: Eq. 14 as printed, Q = V + A
gamma: 0.9
hidden: [15, 15]          # fully connected layers of 15 ReLU units
layers_per_levels: null   # k: max(1, ceil(height levels / k)) layers of hidden[0] units instead (§3); null: hidden
activation: relu
fourier_octaves: 0        # L > 0: a fixed Fourier-feature encoding in front of the first layer, octaves 2^0..2^(L-1) (hopper_rl/agents/networks.py); 0: the paper
weight_init: torch        # torch: PyTorch's nn.Linear default | tutorial: the DQN tutorial's N(0, 0.3) weights, 0.1 biases
bias: true                # bias in the output layer
table: false              # a Q table instead of a network (needs env.observation=index)
table_init: 0.0           # its initial Q-values
terminal_mask: true       # TD target r + γ (1 - terminated) Q_target(s', a*); false: no (1 - done), as Eqs. 10-13 print it and the tutorial codes it
loss: l2
loss_reduction: mean      # mean | sum over the minibatch
dedup_weights: false      # weight transitions by 1 / copies of their (cell, action) in the minibatch
optimizer: rmsprop          # rmsprop | adam | sgd (torch.optim) | rmsprop_tf1 (TF1's RMSProp, the DQN tutorial's: hopper_rl/agents/tf1_rmsprop.py)
lr: 0.0025
lr_end: null              # a float: the step size annealed linearly from lr to this ...
lr_anneal_steps: 0        # ... over this many learning steps, then held (null above: lr throughout, the paper)
batch_size: 32
eps_init: 1.0             # exploration probability, annealed linearly ...
eps_end: 0.1              # ... to this ...
eps_anneal_steps: 3600    # ... over this many learning steps (0.9 / 0.00025, §4.2.1)
target_update_interval: 300   # copy the evaluation net into the target net every N learning steps
target_tau: null          # a float in (0, 1]: instead of copying, move the target tau of the way to the evaluation net every N learning steps (Polyak averaging, TorchRL's SoftUpdate; CleanRL's tau); null: copy (the paper)
learning_starts: 200      # frames collected before the first learning step
prefill_frames: 0         # before frame 0: this many uniform-random moves stored in the memory, not counted as frames (§4.1.2: "up to 200 000 states are explored initially during pre-training")
learn_every: 1            # learning steps only on every n-th frame after learning_starts (the DQN tutorial: 5)
eps_anneal_per: update    # update: ε steps once per learning step (eps_anneal_steps counts updates) | frame: once per frame after learning_starts
updates_per_batch: 1      # learning steps per collected batch (batch = env.num_envs frames)
value_sweeps: 0           # with a Q table (agent.table): Bellman backups over the moves tried so far at each evaluation, up to this many (0: none)
explore: uniform          # uniform: random moves uniform over the 4 | untried: random moves, and exploring starts (env.start_mode=random), pick moves and cells not tried yet first
# The reward the agent learns from; null: the environment's reward (the paper). Metrics, the
# greedy path's score and the oracle always use the environment's reward (env.reward).
learning_reward: null
