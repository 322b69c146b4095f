"""Registers the config's typed schemas (hopper_rl.schema) in Hydra's ConfigStore.

Hydra imports every module of the ``hydra_plugins`` namespace before it composes a config (its
plugin scan), for the entry points, the compose API in tests and notebooks alike: the defaults
lists under ``conf/`` name these schemas, so they must be stored before any composition."""

import hopper_rl.schema  # noqa: F401  (registers on import)
