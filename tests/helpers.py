"""Compose the project's config in-process (no subprocess) for quick training tests."""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

from hopper_rl.config import CONFIG_DIR

DATA = Path(__file__).resolve().parent / "data"
TINY = ["terrain=file", f"terrain.path={DATA / 'detour6.csv'}", "terrain.start=[0,5]", "terrain.goal=[0,0]"]


def compose_cfg(*overrides: str, config_name: str = "config") -> DictConfig:
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name=config_name, overrides=["progress=false", "record.mode=off", *overrides])
