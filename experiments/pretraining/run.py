"""Issue 11 §3, pre-training literally: the paper's agent trained on terrain B, then put on B's
perturbed maps (§4.2.2) (a) as it is, without training, and (b) fine-tuned there, against the same
agent trained there from scratch.

The networks trained on B are the protocol's ``+exp=terrainB`` runs (10 seeds x 200 000 frames,
``experiments/VERDICT.md``); the from-scratch runs are its ``+exp=perturbKpct`` runs, same seeds and
budget. Steps (outputs under ``--out``, default ``/tmp/pretrain``; nothing there is committed):

    python experiments/pretraining/run.py sources  PROTOCOL_SWEEP   # copy terrain B's checkpoints
    python experiments/pretraining/run.py finetune [--frames N] [--eps-init E]   # (b), one sweep
    python experiments/pretraining/run.py report   PROTOCOL_SWEEP --md experiments/pretraining/README.md

``finetune`` is ``python -m hopper_rl.run -m +exp=perturb1pct,...,perturb4pct 'seed=range(10)'
'+agent.init=OUT/sourceB/seed${seed}/checkpoint.pt' hydra/launcher=vectorized`` (one process,
record.mode=off): seed s starts from terrain B's seed-s network and target, with a fresh replay
memory, optimiser and ε schedule (``agent.init`` loads no more). ``report`` evaluates every
network with :func:`hopper_rl.evaluate.evaluate` (what ``python -m hopper_rl.evaluate
checkpoint=... +exp=perturbKpct`` prints) and writes the tables.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

LEVELS = (1, 2, 3, 4)
SEEDS = range(10)


def runs_of(sweep: Path) -> dict[tuple[str, int], Path]:
    """``(experiment, seed) -> run directory`` from a sweep's ``.hydra/overrides.yaml`` files."""
    out = {}
    for d in sorted(p.parent for p in sweep.glob("*/summary.json")):
        lines = (d / ".hydra" / "overrides.yaml").read_text().splitlines()
        over = [line.strip().lstrip("- ").strip("'\"") for line in lines]
        exp = next((o.split("=", 1)[1] for o in over if o.startswith("+exp=")), "default")
        seed = next(int(o.split("=", 1)[1]) for o in over if o.startswith("seed="))
        out[(exp, seed)] = d
    return out


def sources(protocol: Path, out: Path) -> None:
    runs = runs_of(protocol)
    for s in SEEDS:
        src, dst = runs[("terrainB", s)], out / "sourceB" / f"seed{s}"
        dst.mkdir(parents=True, exist_ok=True)
        for name in ("checkpoint.pt", "summary.json"):
            shutil.copy2(src / name, dst / name)
    print(f"copied terrain B's {len(SEEDS)} checkpoints to {out / 'sourceB'}")


def finetune(out: Path, frames: int | None, eps_init: float | None) -> None:
    name = "finetune" + ("" if eps_init is None else f"_eps{eps_init:g}") + ("" if frames is None else f"_{frames}")
    cmd = [sys.executable, "-m", "hopper_rl.run", "-m",
           "+exp=" + ",".join(f"perturb{k}pct" for k in LEVELS), f"seed=range({len(SEEDS)})",
           f"+agent.init={out / 'sourceB'}/seed${{seed}}/checkpoint.pt", "hydra/launcher=vectorized",
           "hydra.launcher.processes=1", "progress=false", "record.mode=off", f"hydra.sweep.dir={out / name}"]
    cmd += [] if frames is None else [f"collector.total_frames={frames}"]
    cmd += [] if eps_init is None else [f"agent.eps_init={eps_init}"]
    print(" ".join(cmd), flush=True)
    subprocess.run(cmd, cwd=ROOT, check=True)


# -- (a) the network trained on B, on each map as it is ------------------------------------------
def zero_shot(out: Path) -> list[dict]:
    """Every source network on B and on B + 1-4 %: ``hopper_rl.evaluate`` with ``+exp=...``'s terrain."""
    from hydra import compose, initialize_config_dir

    from hopper_rl.evaluate import evaluate
    from hopper_rl.terrain import make_terrain

    rows = []
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        for s in SEEDS:
            ckpt = out / "sourceB" / f"seed{s}" / "checkpoint.pt"
            on_b = None
            for k in (0, *LEVELS):
                exp = "terrainB" if k == 0 else f"perturb{k}pct"
                cfg = compose(config_name="evaluate", overrides=[f"checkpoint={ckpt}", f"+exp={exp}"])
                res = evaluate(cfg, terrain_overridden=True)
                path = [tuple(c) for c in res["greedy"]["path"]]
                on_b = path if k == 0 else on_b
                perturbed = set(make_terrain(cfg.terrain).perturbed)
                rows.append({"seed": s, "level": k, "reached": res["greedy"]["reached"],
                             "steps": res["greedy"]["steps"],
                             "fails_by": failure(res["greedy"]), "energy_gap": res["gaps"]["energy"],
                             "discounted_gap": res["gaps"]["discounted"], "same_path_as_on_B": path == on_b,
                             "path_cells_perturbed": sum(c in perturbed for c in path)})
    return rows


def failure(greedy: dict) -> str:
    if greedy["reached"]:
        return "reached"
    path = [tuple(c) for c in greedy["path"]]
    return f"loop after {len(path) - 1} steps" if path[-1] in path[:-1] else "hazard or cap"


def best_replay() -> list[dict]:
    """The best any position-only policy trained on B could do on each map: B's min-energy route,
    replayed cell for cell, scored on the perturbed map (hazard if a move on it became one)."""
    from hydra import compose, initialize_config_dir

    from hopper_rl.oracle import build_model, min_energy_path, path_energy
    from hopper_rl.oracle.graph import move_between
    from hopper_rl.terrain import make_terrain

    rows = []
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        route = None
        for k in (0, *LEVELS):
            terrain = make_terrain(compose(config_name="config", overrides=[
                f"+exp={'terrainB' if k == 0 else f'perturb{k}pct'}"]).terrain)
            model = build_model(terrain)
            best = min_energy_path(model)
            route = best.path if k == 0 else route
            cells = [terrain.index(c) for c in route]
            hazard = any(bool(model.terminal[s, move_between(model, s, n)]) for s, n in zip(cells[:-2], cells[1:-1],
                                                                                             strict=True))
            rows.append({"level": k, "route_energy": None if hazard else path_energy(model, route),
                         "optimum": best.energy, "optimum_steps": best.steps,
                         "route_cells_perturbed": sum(c in set(terrain.perturbed) for c in route)})
    return rows


# -- (b) fine-tuned there, against trained there from scratch ----------------------------------------
def indicators(run_dir: Path) -> dict:
    from experiments.protocol.readings import behaviour
    from hopper_rl.evaluate import run_gaps

    s = json.loads((run_dir / "summary.json").read_text())
    success, steps = behaviour(run_dir)
    gaps = run_gaps(run_dir, s)
    return {"first_success": (s["first_success"] or {}).get("frames"), "converged": s["converged_episode"],
            "reached": s["greedy"]["reached"], "optimal": s["optimal"], "energy_gap": gaps["energy"],
            "discounted_gap": gaps["discounted"], "episodes": s["episodes"], "success_last100": success,
            "median_steps_last100": steps, "fails_by": failure(s["greedy"])}


def ms(values: list, digits: int = 0) -> str:
    """``k/n: mean ± sd [median]`` over the non-null values."""
    present = [v for v in values if v is not None]
    if not present:
        return f"0/{len(values)}"
    sd = statistics.stdev(present) if len(present) > 1 else 0.0
    return (f"{len(present)}/{len(values)}: {statistics.fmean(present):,.{digits}f} ± {sd:,.{digits}f} "
            f"[median {statistics.median(present):,.{digits}f}]")


SHORT_FRAMES, SHORT_EPS = 50_000, 0.1  # the second fine-tuning reading: released at ε = 0.1


def at_frames(run_dir: Path, frames: int) -> dict:
    """A run as it stood at ``frames``: first success by then, and the greedy evaluation there."""
    s = json.loads((run_dir / "summary.json").read_text())
    first = (s["first_success"] or {}).get("frames")
    with (run_dir / "evals.csv").open() as f:
        row = next(r for r in csv.DictReader(f) if int(r["frames"]) == frames)
    return {"first_success": first if first is not None and first <= frames else None,
            "reached": bool(int(row["reached"]))}


def short_variant(scratch: dict, fine: dict) -> list[str]:
    lines = ["", f"### Fine-tuned with ε = {SHORT_EPS:g} from the first frame, {SHORT_FRAMES:,} frames", "",
             f"`python experiments/pretraining/run.py finetune --frames {SHORT_FRAMES} --eps-init {SHORT_EPS:g}`: "
             "a rover released with its pre-trained network would not start exploring at random again "
             f"(ε 1 → 0.1 above); here ε stays at {SHORT_EPS:g}. A smaller budget for CPU time; the "
             f"from-scratch runs read at the same frame ({SHORT_FRAMES:,}: first success by then, and their "
             "greedy evaluation there).", "",
             "| map | start | first success by then (frames) | greedy reaches at the end | energy gap | "
             "discounted gap |",
             "|---|---|---|---|---|---|"]
    for k in LEVELS:
        exp = f"perturb{k}pct"
        sc = [at_frames(scratch[(exp, s)], SHORT_FRAMES) for s in SEEDS]
        lines.append(f"| B + {k} % | from scratch | {ms([x['first_success'] for x in sc])} | "
                     f"{sum(x['reached'] for x in sc)}/{len(sc)} | — | — |")
        dirs = [fine.get((exp, s)) for s in SEEDS]
        if not all(dirs):
            lines.append(f"| B + {k} % | fine-tuned, ε {SHORT_EPS:g} | not run ({sum(map(bool, dirs))} of "
                         f"{len(dirs)} finished) | | | |")
            continue
        ind = [indicators(d) for d in dirs]
        lines.append(f"| B + {k} % | fine-tuned, ε {SHORT_EPS:g} | {ms([x['first_success'] for x in ind])} | "
                     f"{sum(x['reached'] for x in ind)}/{len(ind)} | {ms([x['energy_gap'] for x in ind], 2)} | "
                     f"{ms([x['discounted_gap'] for x in ind], 3)} |")
    return lines


def report(protocol: Path, out: Path, md: Path) -> None:
    zs = zero_shot(out)
    runs = runs_of(protocol)
    lines = ["# Pre-training, literally (issue 11 §3)", "",
             "The paper's agent (Table 2: Double DQN + dueling head + PER, `vertices` observation) trained on "
             "terrain B (`+exp=terrainB`, 10 seeds x 200 000 frames: the protocol's runs, "
             "[`../VERDICT.md`](../VERDICT.md)), then put on B's perturbed maps (`+exp=perturb1pct` ... "
             "`perturb4pct`, perturbation seed 2020): (a) as it is, without training; (b) fine-tuned there "
             "(`agent.init`: B's network and target, fresh replay memory, optimiser and ε schedule, the "
             "protocol's 200 000 frames), against (c) the same agent trained there from scratch (the protocol's "
             "`perturbKpct` runs, same seeds and budget).", "",
             "**What (a) can show.** The `vertices` observation is the cell's four corner coordinates: position "
             "only, no levels. A network trained on B maps each position to the action it learned on B, so on a "
             "perturbed map it can only replay B's route; where a perturbed cell makes a move on that route a "
             "hazard or changes its cost, it cannot see it.", "",
             "Commands (outputs under `/tmp/pretrain`, not committed):", "", "```bash",
             f"python experiments/pretraining/run.py sources {protocol}",
             "python experiments/pretraining/run.py finetune      # one vectorised sweep, 40 agents, 1 process",
             f"python experiments/pretraining/run.py report {protocol} --md {md}", "```", "",
             "## (a) Trained on B, evaluated on each map without training", "",
             "Per seed and map: the greedy path (`python -m hopper_rl.evaluate checkpoint=.../checkpoint.pt "
             "+exp=perturbKpct`): reached, or how it fails (a loop: revisits a cell; hazard or cap); "
             "`=B`: the same cell sequence as on B. Energy gap (reached paths) and discounted gap to each map's "
             "own oracle optimum.", "",
             "| seed | " + " | ".join("B" if k == 0 else f"B + {k} %" for k in (0, *LEVELS)) + " |",
             "|---|" + "---|" * (1 + len(LEVELS))]
    for s in SEEDS:
        cells = []
        for k in (0, *LEVELS):
            r = next(x for x in zs if x["seed"] == s and x["level"] == k)
            text = r["fails_by"] + ("" if k == 0 else (" =B" if r["same_path_as_on_B"] else " (other path)"))
            text += f"; disc. gap {r['discounted_gap']:.3f}"
            text += "" if r["energy_gap"] is None else f"; energy gap {r['energy_gap']:.2f}"
            cells.append(text)
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    lines += ["", "| map | greedy reaches the goal | same path as on B | path crosses a perturbed cell | "
              "energy gap (reached) | discounted gap |", "|---|---|---|---|---|---|"]
    for k in (0, *LEVELS):
        rs = [x for x in zs if x["level"] == k]
        lines.append(f"| {'B' if k == 0 else f'B + {k} %'} | {sum(x['reached'] for x in rs)}/{len(rs)} | "
                     f"{sum(x['same_path_as_on_B'] for x in rs)}/{len(rs)} | "
                     f"{sum(x['path_cells_perturbed'] > 0 for x in rs)}/{len(rs)} | "
                     f"{ms([x['energy_gap'] for x in rs], 2)} | {ms([x['discounted_gap'] for x in rs], 3)} |")
    lines += ["", "The best (a) could be, for any `vertices` policy trained on B: B's min-energy route replayed cell "
              "for cell on each map, against that map's own min-energy optimum (oracle):", "",
              "| map | B's route: perturbed cells on it | its energy there | the map's optimum (steps) |",
              "|---|---|---|---|"]
    replay = best_replay()
    excess = [r["route_energy"] - r["optimum"] for r in replay if r["level"] > 0 and r["route_energy"] is not None]
    for r in replay:
        name = "B" if r["level"] == 0 else f"B + {r['level']} %"
        energy = "hazard" if r["route_energy"] is None else f"{r['route_energy']:.2f}"
        opt = f"{r['optimum']:.2f} ({r['optimum_steps']})"
        lines.append(f"| {name} | {r['route_cells_perturbed']} | {energy} | {opt} |")
    lines += ["", "## (b) Fine-tuned on each map against (c) trained there from scratch", "",
              "Per map, 10 seeds each: 'k/n: mean ± sd [median]' over the seeds that have the value. First "
              "success: frames of *this* training to its first training episode that reached the goal (the "
              "fine-tuned agents had 200 000 frames on B before). Converged episode: the greedy reading "
              "(the episode from which every evaluation gives the same path, reaching the goal). Final: the "
              "greedy path at the end. Behaviour: the last 100 training episodes (ε-greedy).", "",
              "| map | start | first success (frames) | converged episode | final greedy reaches | final energy gap | "
              "final discounted gap | episodes | behaviour: success, last 100 | behaviour: median steps |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    fine = runs_of(out / "finetune") if (out / "finetune").is_dir() else {}
    totals = {}
    for k in LEVELS:
        exp = f"perturb{k}pct"
        for label, source in (("from scratch", runs), ("fine-tuned from B", fine)):
            dirs = [source.get((exp, s)) for s in SEEDS]
            if not all(dirs):
                lines.append(f"| B + {k} % | {label} | not run ({sum(map(bool, dirs))} of {len(dirs)} finished) |"
                             + " |" * 7)
                continue
            ind = [indicators(d) for d in dirs]
            t = totals.setdefault(label, {"first": 0, "reached": 0, "n": 0})
            t["first"] += sum(x["first_success"] is not None for x in ind)
            t["reached"] += sum(x["reached"] for x in ind)
            t["n"] += len(ind)
            lines.append(
                f"| B + {k} % | {label} | {ms([x['first_success'] for x in ind])} | "
                f"{ms([x['converged'] for x in ind])} | "
                f"{sum(x['reached'] for x in ind)}/{len(ind)} ({sum(x['optimal'] for x in ind)} min-energy) | "
                f"{ms([x['energy_gap'] for x in ind], 2)} | {ms([x['discounted_gap'] for x in ind], 3)} | "
                f"{ms([x['episodes'] for x in ind])} | {ms([x['success_last100'] for x in ind], 2)} | "
                f"{ms([x['median_steps_last100'] for x in ind])} |")
    if len(totals) == 2:
        pert = [x for x in zs if x["level"] > 0]
        lines[lines.index("## (a) Trained on B, evaluated on each map without training"):0] = [
            "## Findings", "",
            f"- (a) Without training, {sum(x['reached'] for x in pert)} of {len(pert)} greedy paths (10 seeds x 4 "
            f"maps) reach the target, and {sum(x['same_path_as_on_B'] for x in pert)} of {len(pert)} are B's own "
            "path cell for cell: the networks replay what they learned on B, and on B itself "
            f"{sum(x['reached'] for x in zs if x['level'] == 0)} of 10 reach it (they loop; VERDICT.md). There is "
            "no converged route to carry over, so this cannot test whether one survives; even B's exact "
            f"min-energy route, replayed, would be {min(excess):.2f}-{max(excess):.2f} above the perturbed maps' "
            f"optima ({len(excess)} of {len(LEVELS)} maps without a hazard on it; table below).",
            "- (b) Fine-tuned from B's networks against trained from scratch, same seeds and budget: first success in "
            + " against ".join(f"{t['first']} of {t['n']} runs {label}" for label, t in totals.items())
            + "; a final greedy path reaching the target in "
            + " and ".join(f"{t['reached']} of {t['n']} ({label})" for label, t in totals.items())
            + ". The networks that loop on B start the fine-tuning from a loop.", ""]
    short = out / f"finetune_eps{SHORT_EPS:g}_{SHORT_FRAMES}"
    if short.is_dir():
        lines += short_variant(runs, runs_of(short))
    walls = {label: sorted({json.loads((d / "summary.json").read_text())["wall_seconds"] for d in source.values()})
             for label, source in (("from scratch (protocol sweep, 2 processes)", runs), ("fine-tuned", fine))}
    lines += ["", "Wall seconds per vectorised group (shared 2-core machine, load 5-9 from other work): "
              + "; ".join(f"{k}: {', '.join(f'{w:,.0f}' for w in v)}" for k, v in walls.items() if v) + "."]
    out.mkdir(parents=True, exist_ok=True)
    (out / "zero_shot.json").write_text(json.dumps(zs, indent=1) + "\n")
    md.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("step", choices=["sources", "finetune", "report"])
    ap.add_argument("protocol", type=Path, nargs="?")
    ap.add_argument("--out", type=Path, default=Path("/tmp/pretrain"))
    ap.add_argument("--frames", type=int)
    ap.add_argument("--eps-init", type=float)
    ap.add_argument("--md", type=Path)
    args = ap.parse_args()
    if args.step == "sources":
        sources(args.protocol, args.out)
    elif args.step == "finetune":
        finetune(args.out, args.frames, args.eps_init)
    else:
        report(args.protocol, args.out, args.md or Path("experiments/pretraining/README.md"))
