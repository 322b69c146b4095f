"""Recording on against off, on the one engine (issue 21: "recording on vs off <= 10 %").

The paper's agent (``+exp=discrete``: Double + dueling + PER, Table 2), K = 1, one torch thread
(``threads=1``, the default), each run a fresh ``python -m hopper_rl.run`` process, in rounds: each
round runs every mode once, in an order rotated from round to round (so no mode always runs first
on a cooler or a busier minute). ``record.mode``: ``off``; ``save`` (the ``.rrd`` file); ``serve``
(live: the web viewer's server on loopback, streamed to as the run goes, and the file, headless; no
browser needs to be connected). ``spawn`` opens a native viewer window and ``connect`` needs a
viewer already running, so neither is measured here.

Three numbers per run: the engine's own frames/s (``summary.json``: the training loop, recorder
calls included), the process's wall time (start-up, the recorder's set-up and its final flush
included) and its CPU time, user + system, the children it waited for included (``os.wait4``: the
live server process too). On a shared machine wall times swing by several times from one run to
the next while CPU time barely moves, so the CPU time is the number to read there. Reported:
medians over rounds, and the ratio of each mode to ``off`` as the median of same-round ratios. The
load average is read before every round. A benchmark, not a test.

    python benchmarks/recording_overhead.py [--frames 5000] [--rounds 5] [--modes off save serve] [--out FILE]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER = ["+exp=discrete", "seed=0", "progress=false", "threads=1"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def one_run(mode: str, frames: int, tmp: Path, tag: str) -> dict[str, float]:
    """One training run with ``record.mode=mode``: engine frames/s and process wall seconds."""
    run_dir = tmp / tag
    args = [*PAPER, f"collector.total_frames={frames}", f"record.mode={mode}", f"hydra.run.dir={run_dir}"]
    if mode == "serve":  # a port of its own: other jobs on this machine may hold the default
        args.append(f"record.serve_port={free_port()}")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    log = tmp / f"{tag}.log"
    t0 = time.perf_counter()
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "hopper_rl.run", *args], cwd=tmp, env=env, stdout=out,
                                stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)  # its rusage includes the children it waited for
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"record.mode={mode} failed:\n{log.read_text()[-2000:]}")
    summary = json.loads((run_dir / "summary.json").read_text())
    if summary["frames"] != frames:
        raise RuntimeError(f"record.mode={mode} trained {summary['frames']} frames, not {frames}")
    out = {"fps": float(summary["frames_per_second"]), "wall": wall, "cpu": usage.ru_utime + usage.ru_stime}
    rrd = run_dir / "recording.rrd"
    out["rrd_bytes"] = float(rrd.stat().st_size) if rrd.exists() else 0.0
    return out


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=5000)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--modes", nargs="+", default=["off", "save", "serve"])
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "recording_overhead.md")
    args = p.parse_args()
    if args.modes[0] != "off":
        raise SystemExit("the first mode is the baseline: off")
    started = datetime.datetime.now(datetime.UTC)
    rounds, loads = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            loads.append(load())
            order = args.modes[r % len(args.modes):] + args.modes[: r % len(args.modes)]
            row = {m: one_run(m, args.frames, Path(tmp), f"r{r}_{m}") for m in order}
            rounds.append(row)
            print(f"round {r + 1} (load {loads[-1]}): " + ", ".join(
                f"{m} {row[m]['fps']:.0f} frames/s, {row[m]['wall']:.1f} s, cpu {row[m]['cpu']:.1f} s" for m in order),
                file=sys.stderr)
    loads.append(load())
    ended = datetime.datetime.now(datetime.UTC)
    med = {m: {k: statistics.median(r[m][k] for r in rounds) for k in ("fps", "wall", "cpu", "rrd_bytes")}
           for m in args.modes}

    def ratio(m: str, key: str) -> float:  # time of mode m / time of off, same round, median
        if key == "fps":  # time per frame
            return statistics.median(r["off"]["fps"] / r[m]["fps"] for r in rounds)
        return statistics.median(r[m][key] / r["off"][key] for r in rounds)

    lines = [
        "# Recording on against off, on the one engine",
        "",
        f"`python benchmarks/recording_overhead.py --frames {args.frames} --rounds {args.rounds} "
        f"--modes {' '.join(args.modes)}`, {started:%Y-%m-%d %H:%M}–{ended:%H:%M} UTC, "
        f"{platform.machine()}, {os.cpu_count()} cores, one torch thread; the paper's agent "
        "(`+exp=discrete`: Double + dueling + PER), K = 1, seed 0, each run a fresh process. "
        "Each round runs every mode once, the order rotated from round to round.",
        "",
        f"Load average (1, 5, 15 min) before each round {'; '.join(loads[:-1])}; after the last "
        f"{loads[-1]} (about 1: this benchmark alone; more: other work shared the {os.cpu_count()} cores). "
        "A run's speed drifts from one run to the next, so the ratios are medians of same-round "
        "ratios, not ratios of the medians.",
        "",
        "| record.mode | engine frames/s (median) | time per frame vs off (same round) | process wall s (median) "
        "| wall vs off (same round) | process CPU s (median) | CPU vs off (same round) | .rrd bytes |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for m in args.modes:
        lines.append(f"| {m} | {med[m]['fps']:.0f} | {100 * (ratio(m, 'fps') - 1):+.1f} % | {med[m]['wall']:.1f} "
                     f"| {100 * (ratio(m, 'wall') - 1):+.1f} % | {med[m]['cpu']:.1f} "
                     f"| {100 * (ratio(m, 'cpu') - 1):+.1f} % | {med[m]['rrd_bytes']:.0f} |")
    lines += ["", "Every round, in the order run:", "", "```"]
    for i, (row, ld) in enumerate(zip(rounds, loads, strict=False)):
        lines.append(f"round {i + 1} (load {ld}): " + ", ".join(
            f"{m} {v['fps']:.0f} frames/s {v['wall']:.1f} s cpu {v['cpu']:.1f} s" for m, v in row.items()))
    lines += ["```", ""]
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
