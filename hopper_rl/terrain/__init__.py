"""Terrain layer: §2.1 conversion, generators, perturbation, map files, and the factory
:func:`make_terrain` for the ``terrain`` config group (``conf/terrain/*.yaml``)."""

from __future__ import annotations

from typing import Any

from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from hopper_rl.errors import HopperError
from hopper_rl.terrain.conversion import altitude_to_levels, distances_to_levels, sea_level
from hopper_rl.terrain.distribution import generated
from hopper_rl.terrain.files import from_file, load_levels
from hopper_rl.terrain.generators import discrete, discrete_paper, perturb, surface_a, surface_b
from hopper_rl.terrain.level_map import Cell, Terrain

__all__ = [
    "Cell",
    "Terrain",
    "altitude_to_levels",
    "discrete",
    "discrete_paper",
    "distances_to_levels",
    "from_file",
    "generated",
    "load_levels",
    "make_terrain",
    "perturb",
    "sea_level",
    "surface_a",
    "surface_b",
]


def make_terrain(cfg: DictConfig | dict[str, Any]) -> Terrain:
    """Build the terrain a ``terrain`` config describes: ``_target_`` generator, then perturbation.

    ``perturb.percent`` (default 0) and ``perturb.seed`` apply §4.2.2 to any terrain.
    """
    cfg = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
    pert = cfg.pop("perturb", None) or {}
    cfg.pop("name", None)
    try:
        terrain = instantiate(cfg, _convert_="all")
    except InstantiationException as exc:
        # Hydra wraps the generator's own error; surface ours as it is, anything else on one line.
        if isinstance(exc.__cause__, HopperError):
            raise exc.__cause__ from None
        raise HopperError(" ".join(str(exc).split())) from None
    percent = float(pert.get("percent", 0) or 0)
    if percent:
        terrain = perturb(terrain, percent, int(pert.get("seed", 0)))
    return terrain
