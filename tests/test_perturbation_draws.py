"""experiments/perturbation/draws.py: its seed-2020 rows are the maps the +exp=perturb*pct
experiments train on, and its per-draw facts agree with the oracle."""

import importlib.util
from pathlib import Path

from helpers import compose_cfg

from hopper_rl.oracle import solve
from hopper_rl.terrain import make_terrain

SCRIPT = Path(__file__).resolve().parent.parent / "experiments" / "perturbation" / "draws.py"


def _draws():
    spec = importlib.util.spec_from_file_location("draws", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_seed_2020_rows_are_the_exp_maps(tmp_path):
    mod = _draws()
    data, base = mod.rows(draws=1)
    assert len(data) == 4 * 2
    route = set(solve(make_terrain(compose_cfg("+exp=terrainB").terrain)).min_energy.path)
    for row in (d for d in data if d["exp_draw"]):
        terrain = make_terrain(compose_cfg(f"+exp=perturb{row['percent']}pct").terrain)
        assert row["cells"] == len(terrain.perturbed) == round(row["percent"] * 9)
        assert row["on_route"] == len(set(terrain.perturbed) & route)
        me = solve(terrain).min_energy
        assert (row["energy"], row["steps"]) == (me.energy, me.steps)
        assert row["energy_changed"] == (abs(me.energy - base["energy"]) > 1e-9)
    text = mod.write(tmp_path, 1)
    assert (tmp_path / "draws.csv").read_text().count("\n") == 1 + 8
    assert "python experiments/perturbation/draws.py --draws 1" in text
