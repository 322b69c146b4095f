"""Does the one engine learn what the fused engine learned? The protocol's seven experiments (the
paper's agent, 10 seeds x 200 000 frames each), re-run on the engine that ships, against the fused
engine's runs recorded in ``experiments/<exp>/README.md`` (per-run tables).

Per experiment: first successes k/n and final greedy paths reaching the goal k/n (Fisher exact),
episodes, behaviour success over the last 100 training episodes and frames to the first success
among the seeds that had one (Mann-Whitney); two-sided p-values (``analysis/stats.py``). The two
engines draw their random numbers differently, so seeds are not paired: only the distributions
are compared.

    python experiments/engine_rerun/compare.py multirun/engine_rerun --out experiments/engine_rerun/README.md
        [--experiments discrete terrainB ...]   # default: the seven the sweep holds
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments" / "protocol"))

from readings import behaviour  # noqa: E402

from analysis.stats import fisher_exact_p, mann_whitney_p  # noqa: E402
from hopper_rl.config import PAPER_EXPERIMENTS  # noqa: E402

EXPERIMENTS = list(PAPER_EXPERIMENTS)
OLD_AGENT = "the paper's agent"


def old_runs(exp: str) -> list[dict]:
    """The fused engine's per-run rows for the paper's agent in ``experiments/<exp>/README.md``."""
    out = []
    for line in (ROOT / "experiments" / exp / "README.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 12 or cells[0] != OLD_AGENT or cells[2] != "200,000":
            continue
        first = cells[5]
        out.append({"seed": int(cells[1]), "episodes": int(cells[3].replace(",", "")),
                    "first_success": None if first == "—" else int(first.split("/")[0].strip().replace(",", "")),
                    "reached": cells[7].startswith("reaches"),
                    "behaviour": float(cells[10])})
    return out


def exp_of(job: Path) -> str | None:
    """The ``+exp=NAME`` a sweep job was run with (its Hydra overrides), or None."""
    overrides = job / ".hydra" / "overrides.yaml"
    for line in overrides.read_text().splitlines() if overrides.is_file() else []:
        item = line.strip().removeprefix("- ").strip("'\"")
        if item.startswith("+exp="):
            return item.removeprefix("+exp=")
    return None


def new_runs(sweep: Path, exp: str) -> list[dict]:
    out = []
    for summary_path in sorted(sweep.glob("*/summary.json")):
        if exp_of(summary_path.parent) != exp:
            continue
        s = json.loads(summary_path.read_text())
        success, _ = behaviour(summary_path.parent)
        out.append({"seed": s["seed"], "episodes": s["episodes"],
                    "first_success": None if not s["first_success"] else s["first_success"]["frames"],
                    "reached": bool(s["greedy"]["reached"]), "behaviour": success,
                    "wall_seconds": s["wall_seconds"]})
    return out


def med(values: list[float]) -> str:
    return "—" if not values else f"{statistics.median(values):,.2f}".rstrip("0").rstrip(".")


def compare(old: list[dict], new: list[dict]) -> list[tuple[str, str, str, str]]:
    rows = []
    for name, key in (("first success", "first_success"), ("greedy reaches the goal", "reached")):
        k_old = sum(bool(r[key]) if key == "reached" else r[key] is not None for r in old)
        k_new = sum(bool(r[key]) if key == "reached" else r[key] is not None for r in new)
        rows.append((f"{name} (k/n)", f"{k_old}/{len(old)}", f"{k_new}/{len(new)}",
                     f"{fisher_exact_p(k_old, len(old), k_new, len(new)):.3f} (Fisher)"))
    for name, key in (("episodes", "episodes"), ("behaviour success, last 100", "behaviour"),
                      ("frames to first success (seeds with one)", "first_success")):
        a = [r[key] for r in old if r[key] is not None]
        b = [r[key] for r in new if r[key] is not None]
        p = "—" if not a or not b else f"{mann_whitney_p(a, b):.3f} (Mann-Whitney)"
        rows.append((f"{name}: median", med(a), med(b), p))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sweep", type=Path)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--experiments", nargs="+", default=EXPERIMENTS)
    ap.add_argument("--command", default="python -m hopper_rl.run -m +exp=discrete,terrainB 'seed=range(10)' "
                    "hydra/launcher=vectorized hydra.launcher.processes=2 record.mode=off progress=false "
                    "hydra.sweep.dir=multirun/engine_rerun", help="the sweep's command, for the README")
    ap.add_argument("--commit", default="", help="the engine's commit the sweep ran on")
    args = ap.parse_args()
    lines = ["# The paper's agent on the one engine against the fused engine (same protocol)", "",
             f"`{args.command}`" + (f" (engine at commit {args.commit})" if args.commit else "") + ", then "
             "`python experiments/engine_rerun/compare.py SWEEP --out experiments/engine_rerun/README.md`.", "",
             "Fused engine: the protocol's runs (`experiments/<exp>/README.md`, per-run table, the paper's agent). "
             "One engine: this re-run (autograd, TorchRL's parts). Seeds are not paired (the engines draw "
             "their random numbers differently): distributions are compared, two-sided, p-values unadjusted.", ""]
    for exp in args.experiments:
        old, new = old_runs(exp), new_runs(args.sweep, exp)
        if not old or not new:
            raise SystemExit(f"error: no runs for {exp} (fused {len(old)}, new {len(new)})")
        wall = max(r["wall_seconds"] for r in new)
        lines += [f"## +exp={exp} ({len(old)} vs {len(new)} seeds; re-run wall {wall:,.0f} s per group)", "",
                  "| reading | fused engine | one engine | p |", "|---|---:|---:|---|"]
        lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in compare(old, new)]
        lines += ["", "Per seed (one engine): " + "; ".join(
            f"{r['seed']}: {r['episodes']} ep, first {r['first_success'] or '—'}, "
            f"behaviour {r['behaviour']:.2f}, greedy {'reaches' if r['reached'] else 'fails'}" for r in new), ""]
    text = "\n".join(lines) + "\n"
    if args.out:
        args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
