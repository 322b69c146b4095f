"""TorchRL's own Hydra nodes (``torchrl.trainers.algorithms.configs``) as the source of our parts.

TorchRL 0.15 registers structured configs in Hydra's ConfigStore (groups ``storage``, ``sampler``,
``replay_buffer``, ``optimizer``, ``loss``, ``target_net_updater``, ...). Our ``conf/`` tree holds
one node per part under ``replay.torchrl`` and ``agent.torchrl``, named after those groups, each
with TorchRL's ``_target_`` and its values interpolated from our keys (``${...size}``,
``${....lr}``: the keys users type stay the interface). :func:`torchrl_node` merges such a node onto
the registered one (TorchRL's dataclass: its defaults, its types, and a refusal of any field it does
not have), and the part is ``hydra.utils.instantiate``-d from the result.

Why the merge happens here and not in Hydra's composition: registering TorchRL's configs imports
torch and TorchRL (4-5 s), and a run checks its settings before that
(:mod:`hopper_rl.train.inputs`); and TorchRL also registers top-level groups named like our own
settings (``checkpoint``, ``env``, ``collector``, ``logger``), so a store registered before
composition turns ``checkpoint=PATH`` (``hopper_rl.evaluate``) into a group choice that fails. So
``conf/`` carries the nodes' ``_target_`` and values, and TorchRL's nodes are read
(:func:`torchrl_nodes`) only when a part is built, after the config is composed, and kept out of
the store.
"""

from __future__ import annotations

import copy
import functools
from typing import Any

from hydra.core.config_store import ConfigNode, ConfigStore
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from hopper_rl.errors import HopperError

# TorchRL's ConfigStore groups our parts are built from
GROUPS = ("storage", "sampler", "replay_buffer", "optimizer", "loss", "target_net_updater")


@functools.cache
def torchrl_nodes() -> dict[str, dict[str, DictConfig]]:
    """TorchRL's registered nodes of :data:`GROUPS`, ``{group: {option: structured config}}``.

    Importing TorchRL's configs registers them in Hydra's process-wide ConfigStore, with top-level
    groups named like our own settings (``checkpoint``, ``env``, ``collector``, ``logger``): a
    config composed after that in the same process (a test, a notebook, an in-process sweep's next
    job) would take ``checkpoint=PATH`` for a group choice and fail. So the nodes are read here, and
    what that import added to the store is taken out again (the store's public ``repo``)."""
    repo = ConfigStore.instance().repo
    before = {group: set(entries) if isinstance(entries, dict) else None for group, entries in repo.items()}
    import torchrl.trainers.algorithms.configs  # noqa: F401  (registers TorchRL's nodes)

    nodes = {group: {name.removesuffix(".yaml"): copy.deepcopy(entry.node) for name, entry in repo[group].items()
                     if isinstance(entry, ConfigNode)} for group in GROUPS}
    for group in list(repo):
        if group not in before:
            del repo[group]
        elif isinstance(before[group], set):
            for name in set(repo[group]) - before[group]:
                del repo[group][name]
    return nodes


def registered(group: str, name: str) -> DictConfig:
    """TorchRL's ConfigStore node ``group/name`` (e.g. ``sampler/prioritized``): its structured
    config, typed and closed to other fields (``OmegaConf.merge`` copies it, never changes it)."""
    return torchrl_nodes()[group][name]


def option_for(group: str, target: str) -> str:
    """The option of TorchRL's ``group`` whose node builds ``target`` (e.g. ``random`` for
    ``torchrl.data.replay_buffers.RandomSampler``); a target TorchRL has no node for is refused."""
    for name, node in torchrl_nodes()[group].items():
        if node.get("_target_") == target:
            return name
    raise HopperError(f"TorchRL's ConfigStore has no {group!r} node that builds {target}")


def torchrl_node(group: str, node: Any, key: str, schema: str | None = None) -> DictConfig:
    """``node`` (our config's, at ``key``) merged onto TorchRL's registered node of ``group``: the
    one whose ``_target_`` it names, or ``schema`` (the option whose fields it takes, for a target of
    ours on TorchRL's fields, e.g. the segment sampler on ``sampler/prioritized``).

    The result is resolved, so it no longer depends on the rest of the config. A missing node, or
    a field TorchRL's node does not have or cannot hold, is a one-line :class:`HopperError`."""
    if node is None:
        raise HopperError(f"{key} is missing: the config names no TorchRL {group!r} node to build from")
    try:
        values = OmegaConf.create(OmegaConf.to_container(node, resolve=True))
        name = schema if schema is not None else option_for(group, str(values._target_))
        return OmegaConf.merge(registered(group, name), values)
    except OmegaConfBaseException as exc:
        raise HopperError(f"{key}: {str(exc).splitlines()[0]}") from None


def build(group: str, node: Any, key: str, schema: str | None = None, **kwargs: Any) -> Any:
    """Instantiate the part ``node`` describes from TorchRL's ``group`` node (:func:`torchrl_node`);
    ``kwargs`` are the objects a config cannot hold (the storage, the loss module, parameters)."""
    config = torchrl_node(group, node, key, schema)
    try:
        # _convert_ all: plain lists and dicts for the part (e.g. Adam's betas), never OmegaConf containers
        return instantiate(config, _convert_="all", **kwargs)
    except InstantiationException as exc:  # e.g. a node set by hand with a field its class refuses
        if isinstance(exc.__cause__, HopperError):  # our own factory's refusal, as it said it
            raise exc.__cause__ from None
        raise HopperError(f"{key}: could not build {config._target_}: {exc.__cause__!r}") from None
