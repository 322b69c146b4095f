"""``python -m hopper_rl.sites``: windows on real bodies where a long route exists.

For each body in ``sites.bodies`` (``all`` or a list such as ``[67P,phobos]``), windows are laid
on a latitude/longitude grid (``sites.lat_step``, ``sites.lon_step`` degrees) with the body's
default window and bouncing height (or ``terrain.window`` / ``terrain.l`` when set), each
converted by §2.1; start and goal are the ends of the window's longest route (see
:func:`hopper_rl.terrain.body.longest_route_ends`) and the oracle's min-energy path between them is
computed. Every window whose optimal route has at least ``sites.min_steps`` steps is printed,
roughest (highest hazard share) first, as one JSON line ``{"body", "site", "window_m", "l_m",
"start", "goal", "steps", "energy", "moves", "hazard_share", "levels"}``; a last line per body
counts windows scanned and found. Then, e.g.::

    python -m hopper_rl.plan terrain=body terrain.body=67P terrain.site=[30,-120]
"""

from __future__ import annotations

import json
import sys

import hydra
import numpy as np
from omegaconf import DictConfig, ListConfig

from hopper_rl.env import make_rewards
from hopper_rl.errors import HopperError, exit_on_error
from hopper_rl.oracle import build_model, min_energy_path
from hopper_rl.terrain.body import BODIES, body_terrain, hazard_share


def _bodies(value: object) -> list[str]:
    if value == "all":
        return list(BODIES)
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list | tuple | ListConfig) or not value:
        raise HopperError(f"sites.bodies must be 'all' or a list of {sorted(BODIES)}, got {value!r}")
    out = [str(v) for v in value]
    unknown = [b for b in out if b not in BODIES]
    if unknown:
        raise HopperError(f"sites.bodies: unknown {unknown}; known {sorted(BODIES)}")
    return out


def scan(cfg: DictConfig) -> list[dict]:
    """Every window of the grid, as dicts (``found`` tells which reach ``sites.min_steps``)."""
    sc, tc = cfg.sites, cfg.terrain
    lat_step, lon_step, min_steps = float(sc.lat_step), float(sc.lon_step), int(sc.min_steps)
    if not (lat_step > 0 and lon_step > 0):
        raise HopperError("sites.lat_step and sites.lon_step must be positive")
    rewards = make_rewards(cfg.env.reward)
    rows = []
    for body in _bodies(sc.bodies):
        lo, hi = BODIES[body].lat_range
        lats = np.arange(-90.0 + lat_step, 90.0, lat_step)
        lats = lats[(lats >= lo) & (lats <= hi)]
        for lat in lats:
            for lon in np.arange(-180.0, 180.0, lon_step):
                try:
                    t = body_terrain(body, (float(lat), float(lon)), tc.window, int(tc.height), int(tc.width),
                                     tc.l, models=tc.models)
                except HopperError as exc:
                    if "not found" in str(exc):  # missing models: say so once, not per window
                        raise
                    continue  # no two connected cells: nothing to list
                me = min_energy_path(build_model(t, rewards, str(cfg.env.off_map)))
                if me is None:
                    continue
                rows.append({
                    "body": body, "site": [float(lat), float(lon)], "window_m": t.site.window_m,
                    "l_m": t.site.sea_level.l, "start": list(t.start), "goal": list(t.goal),
                    "steps": me.steps, "energy": me.energy, "moves": me.moves,
                    "hazard_share": round(hazard_share(t.levels), 4),
                    "levels": [int(t.levels.min()), int(t.levels.max())],
                    "found": me.steps >= min_steps,
                })
    return rows


@hydra.main(config_path="../conf", config_name="sites", version_base="1.3")
@exit_on_error
def main(cfg: DictConfig) -> None:
    rows = scan(cfg)
    for body in _bodies(cfg.sites.bodies):
        mine = [r for r in rows if r["body"] == body]
        found = [r for r in mine if r.pop("found")]
        # roughest first: with start and goal at the ends of the longest route, most windows have a
        # long one; the hazard share tells the interesting ones apart
        found.sort(key=lambda r: (-r["hazard_share"], -r["steps"]))
        for r in found:
            print(json.dumps(r))
        print(json.dumps({"body": body, "windows_with_route": len(mine), "found": len(found),
                          "min_steps": int(cfg.sites.min_steps)}))
    sys.stdout.flush()


if __name__ == "__main__":
    from hopper_rl.cli import run_entry

    run_entry(main)
