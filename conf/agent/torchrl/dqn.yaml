# What the DQN family's learner is built from: TorchRL's own ConfigStore nodes
# (torchrl.trainers.algorithms.configs, groups optimizer / target_net_updater / loss), their values
# taken from the agent's keys. Set those keys (agent.lr, agent.optimizer, ...): the vectorised
# engine reads them, not these nodes. Pulled in as agent.torchrl by every agent/*.yaml.
optimizer:                # group optimizer: agent.optimizer picks the option
  rmsprop:
    _target_: torch.optim.RMSprop
    lr: ${....lr}
    foreach: false        # the engine's Q network is one flat tensor: the single-tensor step is faster (the same arithmetic)
  rmsprop_tf1:            # TF1's tf.train.RMSPropOptimizer (the DQN tutorial's): ms from 1, eps inside the root; on TorchRL's rmsprop fields
    _target_: hopper_rl.agents.tf1_rmsprop.TF1RMSprop
    lr: ${....lr}
    alpha: 0.9            # TF1's decay default
    eps: 1.0e-10          # TF1's epsilon default
  adam:
    _target_: torch.optim.Adam
    lr: ${....lr}
    eps: 1.0e-8           # torch's own default (TorchRL's AdamConfig has 1e-4): the optimiser stays torch.optim.Adam's
    foreach: false
  sgd:
    _target_: torch.optim.SGD
    lr: ${....lr}
    foreach: false
target_net_updater:       # target_net_updater/hard: the evaluation net copied into the target net every N learning steps
  _target_: hopper_rl.agents.group.GroupHardUpdate   # TorchRL's HardUpdate; its step skips the parameter walk when no copy is due
  value_network_update_interval: ${...target_update_interval}
soft_target_net_updater:  # target_net_updater/soft, built instead when agent.target_tau is set: Polyak averaging
  _target_: hopper_rl.agents.group.GroupSoftUpdate   # TorchRL's SoftUpdate, stepped every target_update_interval learning steps
  tau: ${oc.select:...target_tau,null}
loss:                     # loss/dqn's fields (DQNLossConfig), built by our factory: GroupDQNLoss over the stacked net (its fast forward)
  _target_: hopper_rl.agents.loss.dqn_loss
  loss_function: ${...loss}
  delay_value: true       # a target network (HardUpdate copies into it)
  double_dqn: ${...double}
  gamma: ${...gamma}      # the TD(0) value estimator's discount
  reduction: ${oc.select:...loss_reduction,null}   # null: DQNLoss's default, the mean
