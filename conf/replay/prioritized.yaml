# Prioritized experience replay (Eq. 16-17) on TorchRL's C++ sum tree. Priority = |TD error|^alpha.
defaults:
  - /hopper_schema/replay/prioritized@_here_   # the typed schema of these keys (hopper_rl/schema.py)
  - _self_

kind: prioritized
size: 20000
alpha: 0.6
beta: 0.4                 # importance-sampling exponent at the start ...
beta_end: 1.0             # ... annealed linearly to this ...
beta_anneal_frames: null  # ... over this many frames (null: the whole run)
eps: 1.0e-6               # added to |TD error| so no transition has zero priority
priority_clip: null       # cap on |TD error| + eps before the power (the DQN tutorial: 1, its abs_err_upper); null: none
beta_increment: null      # β + this per minibatch drawn, up to beta_end (the tutorial: 0.001); null: linear in frames as above
new_priority: seen        # a new transition's priority: seen (TorchRL's: the largest |TD error| ever set) | tree (the tutorial's: the largest now in the memory)
sampling: independent     # independent: TorchRL's B draws on [0, total) | segments: Eq. 17, one draw per equal priority segment
samplers:                 # the sampler each replay.sampling builds: TorchRL has no segment (stratified) PER sampler, so that one is ours
  independent: torchrl.data.replay_buffers.PrioritizedSampler
  segments: hopper_rl.agents.segment_sampler.SegmentPrioritizedSampler

# What the memory is built from: TorchRL's own ConfigStore nodes (torchrl.trainers.algorithms.configs,
# groups storage / sampler / replay_buffer), their values taken from the keys above. Set those keys;
# the vectorised engine reads them, not these nodes.
torchrl:
  storage:                # storage/lazy_tensor
    _target_: torchrl.data.replay_buffers.LazyTensorStorage
    max_size: ${...size}
  sampler:                # sampler/prioritized (segments: ours, on the same fields)
    _target_: ${...samplers.${...sampling}}
    max_capacity: ${...size}
    alpha: ${...alpha}
    beta: ${...beta}
    eps: ${...eps}
    reduction: max        # TorchRL's node leaves it null; PrioritizedSampler's own default
  replay_buffer:          # replay_buffer/tensordict (its storage and sampler: the two nodes above)
    _target_: torchrl.data.replay_buffers.TensorDictReplayBuffer
    priority_key: td_error
