"""Rebuild ``experiments/<name>/`` from sweep directories: results (via ``analysis``) and README.

    .venv/bin/python experiments/build.py SWEEP_DIR [SWEEP_DIR ...] [--staging DIR]

Every finished job (``summary.json``) of the given sweeps is filed under its ``+exp=NAME``
(checkpoints and recordings left behind), each experiment is analysed into
``experiments/NAME/results/`` and its README is written from the measured numbers. Unfinished
jobs are listed and skipped: a README reports what ran to the end.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from omegaconf import OmegaConf  # noqa: E402

from analysis.report import report  # noqa: E402
from analysis.table import PAPER_TABLE3, fmt_stats  # noqa: E402

EXP_DIR = ROOT / "experiments"

EXPERIMENTS: dict[str, dict[str, str]] = {
    "discrete": {"title": "Discrete level map (§4.1, Figs. 9-13)",
                 "paper": "a 30 × 30 plateau map, start [2.5, 27.5] → target [26.5, 3.5]; the converged path has "
                          "48 steps mixing walks, rolls and hops (Fig. 10); steps per episode fall and settle "
                          "(Figs. 11-12); accumulated Qtarget rises and settles (Fig. 13)."},
    "terrainA": {"title": "Continuous terrain A (§4.2, Figs. 14-16, 18 left, 19)",
                 "paper": "surface A converted to levels (§2.1), start [1.5, 1.5] → target [25.5, 27.5]; a "
                          "converged path around the hills (Fig. 16)."},
    "terrainB": {"title": "Continuous terrain B (§4.2, Figs. 14, 15, 17, 18 right, 20)",
                 "paper": "surface B converted to levels, start [4.5, 27.5] → target [23.5, 3.5]; a converged "
                          "path around the central peak (Fig. 17)."},
}
_CHANGE = {True: "the converged path is unchanged from B", False: "the path changes near the perturbed cells"}
for _k in range(1, 5):
    _p = PAPER_TABLE3[_k]
    EXPERIMENTS[f"perturb{_k}pct"] = {
        "title": f"Terrain B with {_k} % of cells perturbed (§4.2.2, Fig. 21, Table 3)",
        "paper": f"{9 * _k} of B's 900 cells changed by ±1 level (☆ in Fig. 21), one run: first success after "
                 f"{_p['frames']:.0f} steps and {_p['seconds']:.0f} s, converged at episode {_p['episode']:.0f} "
                 f"(Table 3); {_CHANGE[_k <= 2]}."}


def exp_name(overrides: list[str]) -> str | None:
    for o in overrides:
        if o.startswith("+exp="):
            return o.split("=", 1)[1]
    return None


def stage(sweeps: list[Path], staging: Path) -> tuple[dict[str, Path], list[str]]:
    """Copy each finished job (without checkpoint and recording) to staging/<exp>/<sweep>-<job>."""
    if staging.exists():
        shutil.rmtree(staging)
    dirs: dict[str, Path] = {}
    skipped = []
    for sweep in sweeps:
        for cfg in sorted(sweep.rglob(".hydra/overrides.yaml")):
            job = cfg.parent.parent
            overrides = [str(o) for o in OmegaConf.load(cfg)]
            name = exp_name(overrides)
            if name is None:
                continue
            if not (job / "summary.json").is_file():
                skipped.append(f"{job} ({' '.join(overrides)}): unfinished")
                continue
            dest = staging / name / f"{sweep.name}-{job.name}"
            shutil.copytree(job, dest, ignore=shutil.ignore_patterns("checkpoint.pt", "*.rrd", "*.tmp"))
            dirs[name] = staging / name
    return dirs, skipped


def agent_label(row: dict[str, Any]) -> str:
    return f"{row['agent']} / {row['replay']}"


def describe(row: dict[str, Any]) -> str:
    """One honest sentence per condition, from the numbers."""
    n = len(row["seeds"])
    ind = row["indicators"]
    frames = fmt_stats(row["frames_run"], "frames")
    parts = [f"**{agent_label(row)}** ({n} seed{'s' if n > 1 else ''}, {frames} frames, "
             f"{fmt_stats(row['wall_seconds'], 'seconds')} s):"]
    fs = ind["frames"]
    if fs["reached"] == 0:
        parts.append("no training episode reached the target;")
    else:
        parts.append(f"first success at {fmt_stats(fs, 'frames')} frames ({fmt_stats(ind['seconds'], 'seconds')} s);")
    parts.append(f"the final greedy path reaches the target in {row['greedy_reached']} of {n} "
                 f"and is min-energy optimal in {row['optimal']} of {n};")
    ce = ind["episode"]
    parts.append("the greedy path never settled on a route to the target." if ce["reached"] == 0 else
                 f"greedy path unchanged from episode {fmt_stats(ce, 'episode')} on ({_gap_text(row)}).")
    return " ".join(parts)


def readme(name: str, rows: list[dict[str, Any]], result_dir: Path, runs: list[dict[str, Any]]) -> str:
    meta = EXPERIMENTS.get(name, {"title": name, "paper": ""})
    table = (result_dir / "table3.md").read_text()
    figures = sorted(p.name for p in result_dir.glob("*.png"))
    faithful = [r for r in rows if r["agent"] != "fast"]
    fast = [r for r in rows if r["agent"] == "fast"]
    lines = [f"# {meta['title']}", "",
             f"**Paper:** {meta['paper']}", "",
             "## Reproduce", "", "```bash",
             f".venv/bin/python -m hopper_rl.run +exp={name}    # the paper's agent, 200k frames (~17 min)",
             f".venv/bin/python -m hopper_rl.run -m +exp={name} agent=fast seed=0,1,2 hydra/launcher=parallel",
             ".venv/bin/python -m analysis multirun/DATE/TIME                  # figures + table", "```", "",
             "The numbers below were measured with (budgets cut to fit a shared 2-core CPU, see "
             "[../README.md](../README.md)):", "", "```bash"]
    for r in rows:
        cmd = " ".join(r["commands"])
        lines.append(cmd)
    lines += ["```", "", "## Measured here", "", table, ""]
    for r in rows:
        lines.append(f"- {describe(r)}")
    lines += ["", "Per run (seed, frames, wall s, first success frames / s, converged episode, final greedy "
              "energy vs the oracle's minimum):", "",
              "| agent | seed | frames | wall s | first success | converged episode | greedy energy | oracle min |",
              "|---|---|---|---|---|---|---|---|"]
    for s in runs:
        fs = s["first_success"]
        g = s["greedy"]
        lines.append(f"| {s['agent']} | {s['seed']} | {s['frames']} | {s['wall_seconds']:.0f} | "
                     f"{_first(fs)} | "
                     f"{s['converged_episode'] if s['converged_episode'] is not None else '—'} | "
                     f"{g['energy'] if g['reached'] else 'not reached'} | {s['oracle']['min_energy']} |")
    lines += ["", "## Comparison with the paper", ""]
    lines += comparison(name, faithful, fast)
    lines += ["", "## Figures", "",
              "All in [`results/`](results/) (full report: [`results/report.md`](results/report.md)).", ""]
    for f in figures:
        lines.append(f"![{f}](results/{f})")
        lines.append("")
    return "\n".join(lines)


def comparison(name: str, faithful: list[dict[str, Any]], fast: list[dict[str, Any]]) -> list[str]:
    out = []
    paper = PAPER_TABLE3.get(int(name[7])) if name.startswith("perturb") else None
    for r in faithful:
        budget = r["frames_run"]["mean"]
        fs = r["indicators"]["frames"]
        ce = r["indicators"]["episode"]
        text = (f"- **The paper's agent** ({agent_label(r)}, Table 2 settings) ran {budget:.0f} frames here, "
                f"{budget / 1000:.0f}k of the 200k the `exp` config gives it")
        if paper:
            text += f" and well short of the paper's first success at {paper['frames']:.0f} frames"
        text += ". "
        if fs["reached"]:
            text += (f"It did reach the target once by chance during training (first success at "
                     f"{fmt_stats(fs, 'frames')} frames), ")
        else:
            text += "No training episode reached the target, "
        text += ("and its greedy path had not converged to a route to the target when the budget ran out: "
                 "**not converged within this budget**. " if ce["reached"] == 0 else
                 f"and its greedy path was the same from episode {fmt_stats(ce, 'episode')} to the end "
                 f"({_gap_text(r)}); with so short a run that is \"converged\" by the definition only, not a "
                 "settled policy. ")
        fps = budget / max(r["wall_seconds"]["mean"], 1e-9)
        text += (f"At {fps:.0f} frames/s on this shared CPU (the paper's i7 did ~475 frames/s by Table 3), the "
                 "paper's budget was out of reach; `collector.total_frames=200000` (the default) is the "
                 "run to make on a free machine. Whether it then converges is open: the prototype measured "
                 "before this project found no stable route in 300 000 steps.")
        out.append(text)
    for r in fast:
        ce = r["indicators"]["episode"]
        text = (f"- **agent=fast** (not the paper's agent: 256 rovers from random starts, a Q table, γ = 1 with "
                f"minus the energy as reward) reached the oracle's minimum energy in {r['optimal']} of "
                f"{len(r['seeds'])} seeds within {fmt_stats(r['wall_seconds'], 'seconds')} s and "
                f"{fmt_stats(r['frames_run'], 'frames')} frames. Its indicator 3 "
                f"({fmt_stats(ce, 'episode')}) counts the episodes of all 256 rovers, and its indicators 1-2 "
                "are reached in the first batch because some random start lies next to the target: neither "
                "is comparable with the paper's single rover from the fixed start.")
        if paper:
            text += (f" For scale: the paper's single rover needed {paper['seconds']:.0f} s to its first success "
                     f"and converged at episode {paper['episode']:.0f}.")
        out.append(text)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweeps", nargs="+", type=Path)
    parser.add_argument("--staging", type=Path, default=Path("/tmp/hopper_experiments_staging"))
    args = parser.parse_args()
    dirs, skipped = stage(args.sweeps, args.staging)
    for s in skipped:
        print(f"skipped: {s}", file=sys.stderr)
    for name, staged in sorted(dirs.items()):
        out = EXP_DIR / name / "results"
        if out.exists():
            shutil.rmtree(out)
        result = report(staged, out)
        runs = [r.summary for r in result["collection"].runs]
        runs.sort(key=lambda s: (s["agent"], s["seed"]))
        rows = result["rows"]
        for row in rows:
            row["commands"] = sorted({_command(r) for r in result["collection"].runs
                                      if r.summary["agent"] == row["agent"]})
        (out / "runs.json").write_text(json.dumps(
            [{k: v for k, v in s.items() if k != "run_name"} for s in runs], indent=1) + "\n")
        (EXP_DIR / name / "README.md").write_text(readme(name, rows, out, runs))
        print(f"{name}: {len(runs)} runs -> {EXP_DIR / name}")
    all_out = EXP_DIR / "results_all"
    if all_out.exists():
        shutil.rmtree(all_out)
    report(args.staging, all_out, figures=False)
    (all_out / "machine.txt").write_text(f"{platform.platform()} python {platform.python_version()}\n")
    return 0


def _gap_text(row: dict[str, Any]) -> str:
    gap = row["final_energy_gap"]
    if gap["reached"] == 0:
        return "a path that does not reach the target"
    if gap["max"] < 1e-9:
        return "the min-energy path"
    spread = f" ± {gap['sd']:.2f}" if gap["reached"] > 1 else ""
    return f"a path {gap['mean']:.2f}{spread} energy above the oracle's minimum, not the min-energy path"


def _first(fs: dict | None) -> str:
    return "—" if fs is None else f"{fs['frames']} / {fs['seconds']:.0f} s"


def _command(run: Any) -> str:
    overrides = [o for o in run.overrides if not o.startswith("seed=")]
    return ".venv/bin/python -m hopper_rl.run -m " + " ".join(overrides) + " seed=... hydra/launcher=joblib"


if __name__ == "__main__":
    sys.exit(main())
