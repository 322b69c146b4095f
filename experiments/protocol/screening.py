"""Screening the readings the paper leaves open (issue 11 §2): the paper's agent, one reading changed
at a time from today's defaults, a few seeds each, in the vectorised engine; then a table per
reading against the paper's indicators (first success 110k-180k frames, convergence after
4 296-7 665 episodes, Table 3).

    # train (one sweep per reading, one process, nice 10); SWEEP_ROOT/<exp>/<reading>/<job>/
    python experiments/protocol/screening.py run /tmp/screen --exp terrainB --seeds 0,1,2
    python experiments/protocol/screening.py run /tmp/screen --readings learn_every5,off_map_hazard
    # the tables, from whatever run directories exist
    python experiments/protocol/screening.py report /tmp/screen --out experiments/protocol/screening.md

``baseline`` is today's defaults; ``--baseline-from DIR`` reads it from an earlier sweep of the
same experiment (e.g. the 10-seed protocol: the vectorised engine's results per seed do not depend
on the group an agent trained in, so its seeds are these runs) instead of training it again.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
for p in (str(ROOT), str(HERE)):
    if p not in sys.path:
        sys.path.insert(0, p)

from readings import behaviour, experiment_of, fmt, greedy_failure  # noqa: E402

# reading -> the overrides that change it (one at a time from today's defaults)
READINGS: dict[str, list[str]] = {
    "baseline": [],
    "observation_rectangle": ["env.observation=rectangle"],
    "observation_relative": ["env.observation=relative"],
    "learn_every5": ["agent.learn_every=5"],
    "learn_every5_eps_per_frame": ["agent.learn_every=5", "agent.eps_anneal_per=frame"],
    "max_steps200": ["env.max_steps=200"],
    "max_steps_none": ["env.max_steps=200000"],  # no cap within a 200k-frame run
    "off_map_hazard": ["env.off_map=hazard"],
    "sampling_segments": ["replay.sampling=segments"],
    "slip0.1": ["env.slip=0.1"],
    # combinations: the readings that shorten episodes (hazard at the map's edge, a 200-step cap)
    # with the tutorial's cadence, which learns 5x less per frame
    "hazard_cap200_every5": ["env.off_map=hazard", "env.max_steps=200", "agent.learn_every=5"],
    "hazard_cap200": ["env.off_map=hazard", "env.max_steps=200"],
    # the two readings that found the target most often (hazards more episodes, segments 3/3 seeds)
    "hazard_segments": ["env.off_map=hazard", "replay.sampling=segments"],
    "dueling_paper": ["agent.dueling_form=paper"],
    "layers_per_levels4": ["agent.layers_per_levels=4"],
}
DEFAULT_READINGS = list(READINGS)
PAPER_FIRST = (110_000, 180_000)  # Table 3: frames to first success, 109 978-180 504
PAPER_CONVERGED = (4_000, 8_000)  # Table 3: 4 296-7 665 episodes


def command(exp: str, reading: str, seeds: str, frames: int, sweep_dir: Path, extra: list[str]) -> list[str]:
    return ["nice", "-n", "10", sys.executable, "-m", "hopper_rl.run", "-m", f"+exp={exp}", f"seed={seeds}",
            *READINGS[reading], *extra, f"collector.total_frames={frames}", "hydra/launcher=vectorized",
            "hydra.launcher.processes=1", "record.mode=off", "progress=false", f"hydra.sweep.dir={sweep_dir}"]


def run(args: argparse.Namespace) -> None:
    names = args.readings.split(",") if args.readings else DEFAULT_READINGS
    for name in names:
        if name not in READINGS:
            raise SystemExit(f"error: unknown reading {name!r}; one of {', '.join(READINGS)}")
    for name in names:
        if name == "baseline" and args.baseline_from:
            continue
        out = args.root / args.exp / name
        if out.exists() and len(list(out.glob("*/summary.json"))) == len(args.seeds.split(",")):
            print(f"{name}: done ({out})", flush=True)
            continue
        cmd = command(args.exp, name, args.seeds, args.frames, out, args.override)
        print(f"{name}: {shlex.join(cmd)}", flush=True)
        r = subprocess.run(cmd, cwd=ROOT, env={**os.environ, "HYDRA_FULL_ERROR": "0"})
        print(f"{name}: exit {r.returncode}", flush=True)


def _runs(sweep: Path, exp: str, seeds: set[int] | None) -> list[tuple[Path, dict]]:
    out = []
    for path in sorted(sweep.glob("*/summary.json")):
        s = json.loads(path.read_text())
        if experiment_of(path.parent) == exp and (seeds is None or int(s["seed"]) in seeds):
            out.append((path.parent, s))
    return out


def row(name: str, runs: list[tuple[Path, dict]], source: str) -> dict:
    s = [x[1] for x in runs]
    n = len(s)
    first = [x["first_success"] for x in s if x["first_success"]]
    conv = [x["converged_episode"] for x in s if x["converged_episode"] is not None]
    beh = [behaviour(d) for d, _ in runs]
    fails: dict[str, int] = {}
    for x in s:
        if not x["greedy"]["reached"]:
            fails[greedy_failure(x)] = fails.get(greedy_failure(x), 0) + 1
    in_window = sum(PAPER_FIRST[0] <= f["frames"] <= PAPER_FIRST[1] for f in first)
    return {
        "reading": name, "n": n, "source": source,
        "first": f"{len(first)}/{n}", "first_frames": fmt([f["frames"] for f in first]),
        "first_in_window": f"{in_window}/{n}",
        "first_episode": fmt([f["episode"] for f in first]),
        "episodes": fmt([x["episodes"] for x in s]),
        "reached": f"{sum(x['greedy']['reached'] for x in s)}/{n}", "optimal": f"{sum(x['optimal'] for x in s)}/{n}",
        "fails": ", ".join(f"{k} {v}" for k, v in sorted(fails.items())) or "—",
        "converged": f"{len(conv)}/{n}: {fmt(conv)}",
        "last100": fmt([b[0] for b in beh if b[0] is not None], 2),
        "steps100": fmt([b[1] for b in beh if b[1] is not None]),
        "optimum_steps": s[0]["oracle"]["min_energy_steps"] if s else None,
        "mean_first": statistics.fmean([f["frames"] for f in first]) if first else None,
        "mean_episodes": statistics.fmean([x["episodes"] for x in s]) if s else None,
    }


def report(args: argparse.Namespace) -> None:
    lines = ["# Screening the readings the paper leaves open", "",
             "Made by `python experiments/protocol/screening.py report "
             f"{args.root}{' --baseline-from ' + str(args.baseline_from) if args.baseline_from else ''} "
             f"--out {args.out}` from the run directories of `screening.py run` (commands in the script; the "
             "paper's agent, `+exp=EXP`, 200 000 frames, vectorised engine). One reading changed at a time from "
             "today's defaults. Mean ± sd over the seeds that have the value; 'k/n' counts seeds. "
             f"Paper (Table 3): first success after {PAPER_FIRST[0]:,}-{PAPER_FIRST[1]:,} frames, convergence after "
             f"{PAPER_CONVERGED[0]:,}-{PAPER_CONVERGED[1]:,} episodes. 'greedy': the final ε = 0 path; 'last 100': "
             "success rate and median steps of the last 100 training episodes (ε-greedy).", ""]
    seeds = {int(x) for x in args.seeds.split(",")} if args.seeds else None
    for exp_dir in sorted(p for p in args.root.iterdir() if p.is_dir()):
        exp = exp_dir.name
        rows = []
        for name in READINGS:
            if name == "baseline" and args.baseline_from:
                runs, source = _runs(args.baseline_from, exp, seeds), str(args.baseline_from)
            else:
                runs, source = (_runs(exp_dir / name, exp, seeds) if (exp_dir / name).is_dir() else []), "screen"
            if runs:
                rows.append(row(name, runs, source))
        if not rows:
            continue
        lines += [f"## {exp}", "",
                  "| reading | seeds | first success | frames to first success | in 110k-180k | episode of first "
                  "success | episodes (all) | greedy reached | optimal | greedy fails by | converged episode "
                  "(greedy) | last 100: success | last 100: median steps (optimum) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| {r['reading']} | {r['n']} | {r['first']} | {r['first_frames']} | {r['first_in_window']} "
                         f"| {r['first_episode']} | {r['episodes']} | {r['reached']} | {r['optimal']} | {r['fails']} "
                         f"| {r['converged']} | {r['last100']} | {r['steps100']} ({r['optimum_steps']}) |")
        lines.append(f"| paper (Table 3, B perturbed) | — | all | {PAPER_FIRST[0]:,}-{PAPER_FIRST[1]:,} | — | — | "
                     f"{PAPER_CONVERGED[0]:,}-{PAPER_CONVERGED[1]:,} to convergence | converges | 'optimal' | — | "
                     f"{PAPER_CONVERGED[0]:,}-{PAPER_CONVERGED[1]:,} | — | — |")
        lines.append("")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("run")
    r.add_argument("root", type=Path)
    r.add_argument("--exp", default="terrainB")
    r.add_argument("--seeds", default="0,1,2")
    r.add_argument("--frames", type=int, default=200_000)
    r.add_argument("--readings", default="", help=f"comma-separated, of {', '.join(READINGS)}")
    r.add_argument("--baseline-from", type=Path, default=None)
    r.add_argument("--override", action="append", default=[], help="one more override for every reading")
    q = sub.add_parser("report")
    q.add_argument("root", type=Path)
    q.add_argument("--out", type=Path, required=True)
    q.add_argument("--seeds", default="", help="only these seeds (e.g. of --baseline-from)")
    q.add_argument("--baseline-from", type=Path, default=None)
    args = ap.parse_args()
    (run if args.what == "run" else report)(args)


if __name__ == "__main__":
    main()
