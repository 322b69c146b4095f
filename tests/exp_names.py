"""The ``+exp=`` / ``agent=`` / ``+preset=`` names users type, composed: the snapshot that
``tests/test_exp_names.py`` compares against ``tests/data/exp_names_before.json``.

The JSON was written by ``python tests/exp_names.py`` on ``main`` before the renames of issue 23
(``agent=fast`` -> ``agent=tabular``, the ``+exp=`` files that select instead of restating), so the
test shows that every name typed before still composes to the same config and builds the same map.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

sys.path.insert(0, str(Path(__file__).resolve().parent))
from helpers import compose_cfg  # noqa: E402

FIXTURE = Path(__file__).resolve().parent / "data" / "exp_names_before.json"

# Every +exp name of the release before the renames, each alone and with agent=fast (the old name).
EXP_NAMES = ("body_67P_neck", "body_ida", "body_phobos_stickney", "discrete", "discrete_paper",
             "perturb1pct", "perturb2pct", "perturb3pct", "perturb4pct", "terrainA", "terrainB")
COMMANDS: tuple[tuple[str, ...], ...] = (
    (), ("agent=fast",), ("+preset=fast",), ("+preset=paper",), ("+exp=terrainB", "+preset=paper"),
    # the trap: the same percent as +exp=perturb4pct but perturbation seed 0, so another map
    ("+exp=terrainB", "terrain.perturb.percent=4"),
    *((f"+exp={name}",) for name in EXP_NAMES),
    *((f"+exp={name}", "agent=fast") for name in EXP_NAMES),
)


def key(command: tuple[str, ...]) -> str:
    return " ".join(command) or "(defaults)"


def composed(command: tuple[str, ...]) -> dict[str, Any]:
    """The composed config of ``command``, resolved to plain values."""
    return OmegaConf.to_container(compose_cfg(*command), resolve=True)


def built_map(config: dict[str, Any]) -> dict[str, Any]:
    """The map a composed config's terrain builds: its levels, start and goal."""
    from hopper_rl.terrain import make_terrain

    terrain = make_terrain(config["terrain"])
    return {"levels": terrain.levels.tolist(), "start": list(terrain.start), "goal": list(terrain.goal)}


def snapshot() -> dict[str, Any]:
    configs = {key(c): composed(c) for c in COMMANDS}
    maps = {key(c): built_map(configs[key(c)]) for c in COMMANDS if "agent=fast" not in c}
    return {"configs": configs, "maps": maps}


if __name__ == "__main__":
    FIXTURE.write_text(json.dumps(snapshot(), sort_keys=True) + "\n")
    print(f"wrote {FIXTURE}")
