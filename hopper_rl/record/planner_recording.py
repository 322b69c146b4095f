"""A Rerun recording of a planner network's evaluation, step by step (timeline ``step``).

Entities: ``map/true`` (the true level map, static), ``map/believed`` (the map the rover believes
at each step: the prior map with what it has sensed so far), ``map/contradicted`` (crosses on the
believed cells that differ from the truth, per step), ``map/start``, ``map/goal``, ``map/oracle``
(the true optimum, static), ``map/path`` (the path so far), ``map/rover``, and ``value`` (the
policy's value map ``max_a Q`` on its believed map at that step, as a depth image: unreachable
cells are left at the lowest reachable value).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import torch

from hopper_rl.env.observations import map_observation
from hopper_rl.env.rules import Rewards
from hopper_rl.record import colours as pal
from hopper_rl.record.geometry import cell_centres, crosses
from hopper_rl.terrain import Cell, Terrain


def _blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="map", name="true map, believed cells, path"),
            rrb.Spatial2DView(origin="value", name="policy value map"),
        ),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=True,
    )


@torch.no_grad()
def value_map(planner: torch.nn.Module, levels: np.ndarray, cell: Cell, goal: Cell) -> np.ndarray:
    """The planner's ``max_a Q`` per cell ``(H, W)`` on ``levels`` with the rover at ``cell``."""
    obs = torch.as_tensor(map_observation(levels, cell, goal))
    return planner.plan(obs[None]).value[0, 1:-1, 1:-1].numpy()


def record_rollout(path: Path, planner: torch.nn.Module, true: Terrain, cells: Sequence[Cell],
                   rewards: Rewards, off_map: str, oracle_path: Sequence[Cell] | None = None,
                   believed: Sequence[np.ndarray] | None = None) -> Path:
    """Write ``path`` (.rrd): ``cells`` is the path walked (start first); ``believed[t]`` the map
    believed when standing on ``cells[t]`` (default: the true map throughout)."""
    planner.set_rewards(rewards, off_map)
    rec = rr.RecordingStream("hopper_rl_planner", recording_id=f"planner-{true.name}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    rec.save(tmp, default_blueprint=_blueprint())
    rec.log("map/true", rr.Image(pal.level_colours(true.levels), draw_order=0.0), static=True)
    rec.log("map/start", rr.Points2D(cell_centres([true.start]), radii=0.45, colors=[pal.START_COLOUR]),
            static=True)
    rec.log("map/goal", rr.Points2D(cell_centres([true.goal]), radii=0.45, colors=[pal.GOAL_COLOUR]),
            static=True)
    if oracle_path:
        rec.log("map/oracle", rr.LineStrips2D([cell_centres(oracle_path)], radii=0.3,
                                               colors=[pal.ORACLE_COLOUR]), static=True)
    for t, cell in enumerate(cells):
        levels = true.levels if believed is None else np.asarray(believed[min(t, len(believed) - 1)])
        rec.set_time("step", sequence=t)
        rec.log("map/believed", rr.Image(pal.level_colours(levels), draw_order=1.0))
        wrong = np.argwhere(levels != true.levels)
        rec.log("map/contradicted", rr.LineStrips2D(crosses([(int(x), int(y)) for y, x in wrong]), radii=0.06,
                                                     colors=[pal.PERTURBED_COLOUR]))
        rec.log("map/path", rr.LineStrips2D([cell_centres(cells[: t + 1])], radii=0.17,
                                            colors=[pal.GREEDY_REACHED_COLOUR]))
        rec.log("map/rover", rr.Points2D(cell_centres([cell]), radii=0.4, colors=[pal.START_COLOUR]))
        v = value_map(planner, levels, cell, true.goal)
        finite = v[v > rewards.hazard]
        low = float(finite.min()) if finite.size else float(rewards.hazard)
        rec.log("value", rr.DepthImage(np.clip(v, low, None).astype(np.float32), colormap="viridis"))
    rec.flush()
    rec.disconnect()
    tmp.replace(path)
    return path
