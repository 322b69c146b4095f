"""Facts about the stack the project relies on; each fails loudly when a fact stops holding."""

import torch
import torchrl
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictPrioritizedReplayBuffer


def test_versions():
    assert torch.__version__.startswith("2.14.1")
    assert torchrl.__version__ == "0.15.0"


def test_prioritized_buffer_has_its_cpp_sum_tree():
    # With an ABI mismatch (torch 2.13 + torchrl 0.15) this raises "SumSegmentTreeFp32 is not available".
    rb = TensorDictPrioritizedReplayBuffer(alpha=0.6, beta=0.4, storage=LazyTensorStorage(8), batch_size=4)
    rb.extend(TensorDict({"x": torch.arange(8.0)}, batch_size=[8]))
    assert rb.sample().shape == (4,)
