"""Where the config tree lives, for the entry points and for tests that compose it."""

from __future__ import annotations

from pathlib import Path

CONFIG_DIR = str(Path(__file__).resolve().parent.parent / "conf")
