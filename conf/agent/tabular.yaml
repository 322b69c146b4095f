# agent=tabular: the DQN family tuned for the mission's objective (minimum energy, ties -> fewest
# steps), not the paper's: a pessimistic Q table on the cell index, γ = 1 with a learning reward
# that is minus the energy (and a small step cost), Double DQN targets, SGD on a summed,
# duplicate-weighted loss, much exploration. The oracle only scores it. Only agent keys here; the
# rovers, replay memory and stopping rule it is meant for are the preset conf/preset/tabular.yaml,
# pulled in below (the one place that supplies them) so that `agent=tabular` alone is the whole
# configuration. Its old name `agent=fast` (conf/agent/fast.yaml) is a deprecated alias.
defaults:
  - /preset: tabular
  - /hopper_schema/agent/tabular@_here_   # the typed schema of these keys (hopper_rl/schema.py)
  - torchrl: dqn           # agent.torchrl: the TorchRL nodes the learner is built from
  - _self_

name: tabular
double: true
dueling: false
gamma: 1.0
table: true             # a Q table on the cell index (tabular Q-learning in DQN form) ...
table_init: -1000.0     # ... starting pessimistic (at the hazard reward): values rise from the goal out
hidden: []
activation: relu
bias: false
loss: l2
loss_reduction: sum     # with SGD and dedup_weights each sampled entry moves 2 * lr * (target - Q) ...
dedup_weights: true     # ... (duplicates in a minibatch averaged): tabular Q-learning, step size 2 * lr
optimizer: sgd
lr: 0.5
batch_size: 1024
eps_init: 1.0
eps_end: 0.5             # Q-learning is off-policy: exploring more costs the greedy path nothing
eps_anneal_steps: 500
target_update_interval: 2
learning_starts: 1000
updates_per_batch: 8
value_sweeps: 10000      # at each evaluation, Bellman backups of the table over the moves tried so far until they change nothing (at most this many) ...
explore: untried         # ... and exploration aimed at untried moves: random moves pick a cell's untried actions first, exploring starts cells with untried actions
learning_reward:         # per move: move_scale * env move reward - step_cost; goal/hazard as given
  move_scale: 20.0        # a roll costs 1, a hop 2 ...
  step_cost: 0.02         # ... and every step 0.02: fewer steps win only among equal energies
  goal: 0.0               # with γ = 1 the value is minus the cost to go
  hazard: -1000.0         # worse than any route (a route would need energy 50, 500 hops, to cost more)
