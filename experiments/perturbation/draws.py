"""§4.2.2 over many perturbation draws, oracle side: does a k % perturbation of terrain B touch the
min-energy route, and does it change the optimum (min-energy and discounted γ = 0.9)?

The paper perturbed B once per level (1-4 %) and reports that the converged route was untouched
at 1-2 % and changed at 3-4 %. One draw says little: here every level gets ``--draws`` draws
(perturbation seeds 0..N-1) plus seed 2020, the draw the ``+exp=perturbKpct`` experiments use.
For each draw: how many perturbed cells lie on the original min-energy route (and next to it),
whether that route is still feasible and what it costs now, and whether the min-energy optimum's
energy / steps / path and the discounted optimum's value / path change. The learned path needs
training runs (the lead's sweep); this is the exact-planner half.

    python experiments/perturbation/draws.py [--draws 25] [--out experiments/perturbation]
"""

from __future__ import annotations

import argparse
import csv
import datetime
import subprocess
from pathlib import Path

from hydra import compose, initialize_config_dir

from hopper_rl.config import CONFIG_DIR
from hopper_rl.env.rules import Rewards
from hopper_rl.oracle import build_model, path_energy, solve
from hopper_rl.terrain import make_terrain, perturb

LEVELS = (1, 2, 3, 4)
EXP_SEED = 2020  # conf/exp/perturb*pct.yaml
GAMMA = 0.9


def _base_terrain():
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+exp=terrainB"])
    return make_terrain(cfg.terrain), float(cfg.agent.gamma), str(cfg.env.off_map)


def _neighbours(cells: set) -> set:
    return {(x + dx, y + dy) for x, y in cells for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))} - cells


def rows(draws: int) -> tuple[list[dict], dict]:
    base, gamma, off_map = _base_terrain()
    assert gamma == GAMMA, gamma
    rewards = Rewards()
    plan0 = solve(base, rewards, gamma, off_map)
    me0, disc0 = plan0.min_energy, plan0.discounted
    route = set(me0.path)
    near = _neighbours(route)
    disc_route = set(disc0.path or [])
    base_info = {"energy": me0.energy, "steps": me0.steps, "moves": me0.moves,
                 "disc_value": disc0.value, "disc_steps": None if disc0.path is None else len(disc0.path) - 1,
                 "disc_energy": None if disc0.path is None
                 else path_energy(build_model(base, rewards, off_map), disc0.path)}
    out = []
    for pct in LEVELS:
        for seed in [*range(draws), EXP_SEED]:
            t = perturb(base, pct, seed)
            cells = set(t.perturbed)
            plan = solve(t, rewards, gamma, off_map)
            model = build_model(t, rewards, off_map)
            old_cost = path_energy(model, me0.path)  # None: the old route has a hazard now
            me = plan.min_energy
            disc = plan.discounted
            out.append({
                "percent": pct, "seed": seed, "exp_draw": seed == EXP_SEED, "cells": len(cells),
                "on_route": len(cells & route), "next_to_route": len(cells & near),
                "on_discounted_route": len(cells & disc_route),
                "old_route_feasible": old_cost is not None,
                "old_route_energy": old_cost,
                "old_route_optimal": old_cost is not None and me is not None and abs(old_cost - me.energy) < 1e-9,
                "reachable": plan.reachable,
                "energy": None if me is None else me.energy, "steps": None if me is None else me.steps,
                "energy_changed": me is None or abs(me.energy - me0.energy) > 1e-9,
                "path_changed": me is None or me.path != me0.path,
                "disc_value": disc.value,
                "disc_value_changed": abs(disc.value - disc0.value) > 1e-12,
                "disc_path_changed": disc.path != disc0.path,
                "disc_reaches_goal": disc.reaches_goal,
            })
    return out, base_info


def _pct(xs) -> str:
    xs = list(xs)
    return f"{sum(xs)}/{len(xs)}"


def write(out_dir: Path, draws: int) -> str:
    data, base = rows(draws)
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / "draws.csv.tmp"
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(data[0]))
        w.writeheader()
        w.writerows(data)
    tmp.replace(out_dir / "draws.csv")
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    lines = [
        "# Perturbation protocol over many draws (§4.2.2), exact planner",
        "",
        f"Command: `python experiments/perturbation/draws.py --draws {draws}` "
        f"({datetime.date.today()}; `uptime`: {load}). Per-draw rows: [`draws.csv`](draws.csv).",
        "",
        f"Terrain B as in `+exp=terrainB` (start [4, 27], target [23, 3], γ = {GAMMA}, off-map blocked). "
        f"Unperturbed: min-energy route {base['steps']} steps at energy {base['energy']:.2f} "
        f"({base['moves']}); discounted optimum {base['disc_steps']} steps at energy "
        f"{base['disc_energy']:.2f}, value {base['disc_value']:.4f}.",
        "",
        f"Each level: perturbation seeds 0..{draws - 1} ({draws} draws; `perturb(B, k, seed)`: round(k % of 900) "
        "cells, never start or target, each ±1 level). Counts are draws out of the level's draws.",
        "",
        "| perturbed | cells | draws touching the route | mean cells on route | route still feasible "
        "| route still min-energy | min-energy cost changed | min-energy path changed | discounted value changed "
        "| discounted path changed |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for pct in LEVELS:
        r = [d for d in data if d["percent"] == pct and not d["exp_draw"]]
        lines.append(
            f"| {pct} % | {r[0]['cells']} | {_pct(d['on_route'] > 0 for d in r)} "
            f"| {sum(d['on_route'] for d in r) / len(r):.2f} | {_pct(d['old_route_feasible'] for d in r)} "
            f"| {_pct(d['old_route_optimal'] for d in r)} "
            f"| {_pct(d['energy_changed'] for d in r)} | {_pct(d['path_changed'] for d in r)} "
            f"| {_pct(d['disc_value_changed'] for d in r)} | {_pct(d['disc_path_changed'] for d in r)} |")
    lines += [
        "",
        f"The seed-{EXP_SEED} draws (the maps `+exp=perturb1pct` … `perturb4pct` train on):",
        "",
        "| perturbed | cells on route | next to route | route still feasible (its energy) | min-energy optimum "
        "| cost changed | path changed | discounted path changed |",
        "|---|---:|---:|---|---|---|---|---|",
    ]
    for d in (d for d in data if d["exp_draw"]):
        feas = f"yes ({d['old_route_energy']:.2f})" if d["old_route_feasible"] else "no (a hazard)"
        opt = "unreachable" if not d["reachable"] else f"{d['steps']} steps, {d['energy']:.2f}"
        lines.append(f"| {d['percent']} % | {d['on_route']} | {d['next_to_route']} | {feas} | {opt} "
                     f"| {'yes' if d['energy_changed'] else 'no'} | {'yes' if d['path_changed'] else 'no'} "
                     f"| {'yes' if d['disc_path_changed'] else 'no'} |")
    lines += [
        "",
        "Columns: *touching* = at least one perturbed cell on the unperturbed min-energy route; *still "
        "feasible* = that route has no hazard on the perturbed map; *still min-energy* = it costs the perturbed "
        f"map's optimum; *cost changed* = the optimum's energy differs from {base['energy']:.2f}; "
        "*path changed* = the optimum "
        "(Dijkstra, ties to fewest steps, then action order) is another cell sequence, possibly an equally cheap "
        "one. Discounted: the γ = 0.9 optimum's value at the start and its greedy path. The paper's statement "
        "(1–2 % left the converged route untouched, 3–4 % changed it) is about one draw per level; the table "
        "gives how often a random draw of each level does either. The learned path on these draws needs the "
        "training sweep and is not here.",
        "",
    ]
    text = "\n".join(lines)
    tmp = out_dir / "draws.md.tmp"
    tmp.write_text(text)
    tmp.replace(out_dir / "draws.md")
    return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--draws", type=int, default=25)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent)
    args = ap.parse_args()
    print(write(args.out, args.draws))


if __name__ == "__main__":
    main()
