"""Where the config tree lives, and which of its settings do not change what is learned."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

CONFIG_DIR = str(Path(__file__).resolve().parent.parent / "conf")

# The paper's seven experiments (its Figs. 9-21, Table 3), as `+exp=` names in the order its tables
# list them: the protocol, the verdict, the search and the benchmarks all run or read these.
PAPER_EXPERIMENTS = ("discrete", "terrainA", "terrainB", "perturb1pct", "perturb2pct", "perturb3pct", "perturb4pct")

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

# Settings added after the checkpoint format (hopper_rl.checkpoint/1) was fixed, each with the value
# that does what the code did before the key existed (every one was added "off by default"). A
# checkpoint written before a key existed lacks it; resuming it with the key at this value is not a
# change (train/checkpoint.py), at any other value it is. tests/test_torchrl_nodes.py checks
# that each value is still the composed default, so the table cannot drift from conf/.
ADDED_KEYS: dict[str, Any] = {
    "agent.dueling_form": "mean",
    "agent.layers_per_levels": None,
    "agent.weight_init": "torch",
    "agent.terminal_mask": True,
    "agent.prefill_frames": 0,
    "agent.fourier_octaves": 0,
    "agent.lr_end": None,
    "agent.lr_anneal_steps": 0,
    "agent.value_sweeps": 0,
    "agent.explore": "uniform",
    "agent.target_tau": None,
}

# Group options renamed (issue 23), {group: {old: new}}: the old file stays for one release as an
# alias that composes to exactly the new option's config; choosing it prints one warning line.
DEPRECATED_OPTIONS = {"agent": {"fast": "tabular"}, "preset": {"fast": "tabular"}}


def deprecated_choices(overrides: list[str]) -> list[str]:
    """One warning line for each deprecated group option the command-line ``overrides`` choose,
    sweeps included (``agent=fast,dqn``)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    lines = []
    for override in OverridesParser.create().parse_overrides(overrides):
        renamed = DEPRECATED_OPTIONS.get(override.key_or_group, {})
        values = (list(override.sweep_string_iterator()) if override.is_sweep_override()
                  else [override.get_value_element_as_str()])
        for old in (v for v in values if v in renamed):
            lines.append(f"warning: {override.key_or_group}={old} is deprecated, use "
                         f"{override.key_or_group}={renamed[old]} (the same configuration); the old name "
                         f"goes in the next release")
    return lines


class DeprecatedNames(Callback):
    """Hydra callback (conf/config.yaml ``hydra.callbacks``): warn, on stderr, once per command,
    of each deprecated option it chooses. The alias itself composes the new option's config."""

    def _warn(self, config: DictConfig) -> None:
        for line in deprecated_choices(list(config.hydra.overrides.task)):
            print(line, file=sys.stderr)

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._warn(config)

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._warn(config)
