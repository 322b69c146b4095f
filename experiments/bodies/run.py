"""Measure the oracle and ``agent=tabular`` on the real-body sites (``conf/exp/body_*.yaml``).

    .venv/bin/python experiments/bodies/run.py [--seeds 0 1] [--out experiments/bodies/results.md]

For each site, with the paper's constant costs and with the gravity-scaled costs
(``terrain.gravity=true``): the oracle's plan (``python -m hopper_rl.plan +exp=NAME``) and
``agent=tabular`` runs (``python -m hopper_rl.run +exp=NAME seed=S``, run directories under /tmp),
then a Markdown table with the command beside each number. Needs the models (``make bodies``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SITES = ("body_67P_neck", "body_ida", "body_phobos_stickney")


def _py(*args: str) -> subprocess.CompletedProcess:
    cmd = ["nice", "-n", "5", sys.executable, "-m", *args]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"error: {' '.join(args)} failed: {r.stderr.strip().splitlines()[-1:]}")
    return r


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--gravity-seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--out", default=str(REPO / "experiments" / "bodies" / "results.md"))
    ap.add_argument("--from-json", help="rewrite the report from a results.json (and its load line) only")
    a = ap.parse_args()
    if a.from_json:
        saved = json.loads(Path(a.from_json).read_text())
        Path(a.out).write_text(report(saved["rows"], saved["load"], saved["date"]))
        return
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="bodies_"))
    for name in SITES:
        for gravity in (False, True):
            extra = ["terrain.gravity=true"] if gravity else []
            plan = json.loads(_py("hopper_rl.plan", f"+exp={name}", *extra).stdout)
            me, m = plan["min_energy"], plan["map"]
            rows.append({"site": name, "gravity": gravity, "who": "oracle", "seed": None,
                         "energy": me["energy"], "steps": me["steps"], "moves": me["moves"], "map": m,
                         "cmd": " ".join(["python -m hopper_rl.plan", f"+exp={name}", *extra])})
            for seed in (a.gravity_seeds if gravity else a.seeds):
                run_dir = tmp / f"{name}_g{int(gravity)}_s{seed}"
                args = [f"+exp={name}", f"seed={seed}", *extra, f"hydra.run.dir={run_dir}", "progress=false",
                        "record.mode=off"]
                _py("hopper_rl.run", *args)
                s = json.loads((run_dir / "summary.json").read_text())
                g = s["greedy"]
                rows.append({"site": name, "gravity": gravity, "who": "agent=tabular", "seed": seed,
                             "energy": g["energy"], "steps": g["steps"], "optimal": s["optimal"],
                             "frames": s["frames"], "wall_seconds": s["wall_seconds"],
                             "cmd": " ".join(["python -m hopper_rl.run", *args[:-3]])})
                print(name, gravity, seed, g["energy"], g["steps"], s["optimal"], s["wall_seconds"], flush=True)
    date = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    Path(a.out).write_text(report(rows, load, date))
    (Path(a.out).parent / "results.json").write_text(json.dumps({"date": date, "load": load, "rows": rows},
                                                                indent=1) + "\n")


def report(rows: list[dict], load: str, date: str) -> str:
    oracle = {(r["site"], r["gravity"]): r for r in rows if r["who"] == "oracle"}
    out = [
        "# Real small bodies: the oracle and `agent=tabular` on three sites",
        "",
        f"Measured {date} on `{platform.node()}` ({os.cpu_count()} CPUs, shared by six engineers: "
        f"`uptime` before: `{load}`), with `python experiments/bodies/run.py` "
        "(models from `make bodies`). Wall seconds are timings on a shared machine, not claims.",
        "",
        "Sites (`conf/exp/body_*.yaml`; 30 x 30 cells; levels by §2.1 from the centre of mass):",
        "",
        "| site | body, lat/lon (model frame) | window, cell, l | d_n .. d_f (m) | levels | hazard share |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["who"] == "oracle" and not r["gravity"]:
            m = r["map"]
            lv = [int(k) for k in m["levels"]]
            out.append(f"| `{r['site']}` | {m['body']} {m['site']} | {m['window_m']:g} m, {m['cell_m']:g} m, "
                       f"{m['l_m']:g} m | {m['d_n_m']:.0f} .. {m['d_f_m']:.0f} | {min(lv)} .. {max(lv)} | "
                       f"{m['hazard_share']:.3f} |")
    out += [
        "",
        "Results (energy = minus the sum of move rewards; with gravity each walk/roll/hop costs the",
        "paper's value times the mean relative surface gravity of its two cells):",
        "",
        "| site | costs | who | seed | energy | gap to oracle | steps | optimal | frames | wall s | command |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        costs = "gravity" if r["gravity"] else "paper"
        if r["who"] == "oracle":
            grav = r["map"].get("gravity")
            note = f" (g/g_ref {grav['min']}..{grav['max']})" if grav else ""
            out.append(f"| `{r['site']}` | {costs}{note} | oracle | | {r['energy']:.9f} | | {r['steps']} | - | | | "
                       f"`{r['cmd']}` |")
        else:
            gap = r["energy"] - oracle[(r["site"], r["gravity"])]["energy"]
            out.append(f"| `{r['site']}` | {costs} | agent=tabular | {r['seed']} | {r['energy']:.9f} | {gap:+.2e} | "
                       f"{r['steps']} | "
                       f"{'yes' if r['optimal'] else 'NO'} | {r['frames']} | {r['wall_seconds']:.0f} | `{r['cmd']}` |")
    out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    main()
