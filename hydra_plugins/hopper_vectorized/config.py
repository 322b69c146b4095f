"""The launcher's structured config, registered when Hydra scans its plugins.

No ``from __future__ import annotations`` in this package: Hydra executes plugin modules without
registering them in ``sys.modules``, and dataclasses then cannot resolve string annotations."""

from dataclasses import dataclass

from hydra.core.config_store import ConfigStore


@dataclass
class VectorizedLauncherConf:
    _target_: str = "hydra_plugins.hopper_vectorized.vectorized_launcher.VectorizedLauncher"
    max_agents: int = 128  # the largest group trained at once (larger sweeps are split)
    processes: int = 1  # groups trained at once, each in its own process (one per core)


ConfigStore.instance().store(group="hydra/launcher", name="hopper_vectorized", node=VectorizedLauncherConf,
                             provider="hopper_rl")
