defaults:
  - /hopper_schema/replay/uniform@_here_   # the typed schema of these keys (hopper_rl/schema.py)
  - _self_

kind: uniform
size: 20000               # replay memory (Table 2)

# What the memory is built from: TorchRL's own ConfigStore nodes (torchrl.trainers.algorithms.configs,
# groups storage / sampler / replay_buffer), their values taken from the keys above. Set those keys;
# the vectorised engine reads them, not these nodes.
torchrl:
  storage:                # storage/lazy_tensor
    _target_: torchrl.data.replay_buffers.LazyTensorStorage
    max_size: ${...size}
  sampler:                # sampler/random
    _target_: torchrl.data.replay_buffers.RandomSampler
  replay_buffer:          # replay_buffer/tensordict (its storage and sampler: the two nodes above)
    _target_: torchrl.data.replay_buffers.TensorDictReplayBuffer
    priority_key: td_error
