"""The paper protocol's wall time on the one engine against the fused engine it replaced (issue 21:
"the paper protocol, 7 experiments x 10 seeds x 200 000 frames: <= 1.5x the fused engine's wall
time measured on the same machine").

Each run is the protocol's command through the CLI, a fresh process, exactly as a user types it
(``hydra/launcher=vectorized``, ``hydra.launcher.processes`` worker processes, ``record.mode=off``):
the 7 ``conf/exp`` experiments x 10 seeds, ``--frames`` frames each. ``--baseline-src DIR`` is a
checkout of the fused engine (its last commit, ad368da: ``git worktree add --detach DIR ad368da``),
run with the same interpreter and ``PYTHONPATH=DIR``. In rounds, the two engines' order swapped
from round to round (this VM's speed drifts by 2-4x between minutes even idle, so only same-round
ratios compare). Reported per run: the command's wall time and CPU time (user + system of the
process and the workers it waited for, ``os.wait4``); each job's ``summary.json`` is read back
(70 of them, each at ``--frames`` frames). At fewer frames than the paper's 200 000 the set-up
(Hydra composition, a map and the oracle per job, spawning the workers: tens of seconds) weighs
more than it would in the full run, so the ratio of the training walls (the largest group's
``wall_seconds``) is given beside the command's. A benchmark, not a test.

    python benchmarks/protocol_wall.py --baseline-src DIR [--frames 200000] [--rounds 1] [--processes 2]
        [--out benchmarks/results/protocol_wall.md]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from hopper_rl.config import PAPER_EXPERIMENTS  # noqa: E402

EXPERIMENTS = PAPER_EXPERIMENTS
SEEDS = 10
JOBS = len(EXPERIMENTS) * SEEDS


def protocol(src: Path, frames: int, processes: int, sweep: Path) -> dict[str, float]:
    """One protocol run of the checkout at ``src``: wall and CPU seconds of the command, and the
    longest group's training wall (``summary.json``'s ``wall_seconds``)."""
    args = ["-m", "hopper_rl.run", "-m", f"+exp={','.join(EXPERIMENTS)}", f"seed=range({SEEDS})",
            "hydra/launcher=vectorized", f"hydra.launcher.processes={processes}", "record.mode=off", "progress=false",
            f"collector.total_frames={frames}", f"hydra.sweep.dir={sweep}"]
    env = {**os.environ, "PYTHONPATH": str(src), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    log = sweep.with_suffix(".log")
    t0 = time.perf_counter()
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, *args], cwd=src, env=env, stdout=out, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)  # its rusage includes the workers it waited for
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"the protocol at {src} failed:\n{log.read_text()[-2000:]}")
    summaries = [json.loads(p.read_text()) for p in sweep.rglob("summary.json")]
    if len(summaries) != JOBS or any(s["frames"] != frames for s in summaries):
        raise RuntimeError(f"the protocol at {src} wrote {len(summaries)} summaries, "
                           f"not {JOBS} of {frames} frames")
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime,
            "train": max(float(s["wall_seconds"]) for s in summaries)}


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--baseline-src", type=Path, required=True)
    p.add_argument("--frames", type=int, default=200_000)
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("--processes", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "protocol_wall.md")
    args = p.parse_args()
    if not (args.baseline_src / "hopper_rl" / "train" / "vectorized.py").exists():
        raise SystemExit(f"--baseline-src {args.baseline_src}: no hopper_rl/train/vectorized.py, not the fused engine")
    engines = {"fused": args.baseline_src.resolve(), "engine": ROOT}
    started = datetime.datetime.now(datetime.UTC)
    rounds, loads = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            loads.append(load())
            order = ["fused", "engine"] if r % 2 == 0 else ["engine", "fused"]
            row = {e: protocol(engines[e], args.frames, args.processes, Path(tmp) / f"r{r}_{e}") for e in order}
            rounds.append(row)
            print(f"round {r + 1} (load {loads[-1]}): " + ", ".join(
                f"{e} {v['wall']:.0f} s wall ({v['train']:.0f} s training), cpu {v['cpu']:.0f} s"
                for e, v in row.items()), file=sys.stderr, flush=True)
    loads.append(load())
    ended = datetime.datetime.now(datetime.UTC)

    def ratio(key: str) -> float:  # the engine's / the fused engine's, same round, median
        return statistics.median(r["engine"][key] / r["fused"][key] for r in rounds)

    def med(e: str, key: str) -> float:
        return statistics.median(r[e][key] for r in rounds)

    lines = [
        "# The paper protocol: the one engine against the fused engine it replaced",
        "",
        f"`python benchmarks/protocol_wall.py --baseline-src <checkout of ad368da> --frames {args.frames} "
        f"--rounds {args.rounds} --processes {args.processes}`, {started:%Y-%m-%d %H:%M}–{ended:%H:%M} UTC, "
        f"{platform.machine()}, {os.cpu_count()} cores, one torch thread per worker. {len(EXPERIMENTS)} "
        f"experiments x {SEEDS} seeds x {args.frames} frames through the CLI (`hydra/launcher=vectorized`, "
        f"{args.processes} worker processes, `record.mode=off`), each engine a fresh command per round, "
        "the order swapped from round to round.",
        "",
        f"Load average (1, 5, 15 min) before each round {'; '.join(loads[:-1])}; after the last {loads[-1]}.",
        "",
        "| engine | command wall s (median) | training wall s, longest group (median) | CPU s (median) |",
        "|---|---:|---:|---:|",
    ]
    for e in ("fused", "engine"):
        lines.append(f"| {e} | {med(e, 'wall'):.0f} | {med(e, 'train'):.0f} | {med(e, 'cpu'):.0f} |")
    lines += [
        "",
        f"The engine's / the fused engine's (median of same-round ratios): command wall **{ratio('wall'):.2f}x**, "
        f"training wall {ratio('train'):.2f}x, CPU {ratio('cpu'):.2f}x (goal: <= 1.5x the wall).",
        "", "Every round, in the order run:", "", "```",
    ]
    for i, (row, ld) in enumerate(zip(rounds, loads, strict=False)):
        lines.append(f"round {i + 1} (load {ld}): " + ", ".join(
            f"{e} {v['wall']:.1f} s wall, {v['train']:.1f} s training, cpu {v['cpu']:.1f} s" for e, v in row.items()))
    lines += ["```", ""]
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
