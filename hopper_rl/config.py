"""Where the config tree lives, and which of its settings do not change what is learned."""

from __future__ import annotations

from pathlib import Path

CONFIG_DIR = str(Path(__file__).resolve().parent.parent / "conf")

# Top-level config groups/keys that change how a run is shown, recorded, checkpointed, resumed or
# threaded, never what it learns. The one list: a resume may change them (train/checkpoint.py),
# and analysis does not split runs into conditions by them (analysis/load.py, which also sets the
# seed aside: it is the replicate, not the condition).
NOT_LEARNING_KEYS = ("resume", "progress", "threads", "record", "checkpoint")


def changes_learning(key: str) -> bool:
    """Whether the dotted config ``key`` (``record.mode``, ``agent.lr``, ...) can change what is learned."""
    return key.lstrip("+~").split(".")[0] not in NOT_LEARNING_KEYS

# Where the config holds TorchRL's own Hydra nodes (hopper_rl/agents/nodes.py) and the one table
# they read (replay.samplers): derived from the keys around them by interpolation. A checkpoint
# written before they existed lacks them; a resume then compares the keys they are derived from.
TORCHRL_NODES = ("replay.torchrl", "agent.torchrl")
DERIVED_KEYS = (*TORCHRL_NODES, "replay.samplers")
