"""Many seeds in one process (``hydra/launcher=vectorized``): aggregate frames/s against a single
run, back to back in one run (not a test).

- ``single run``: ``hopper_rl.train.engine.train`` (a group of one) with the paper's agent (Double +
  Dueling + PER, one rover, one update per frame) on terrain B (``+exp=terrainB``), ``--frames``
  frames. (Before the single-seed TorchRL loop was deleted this row was that loop's.)
- ``vectorised K``: ``hopper_rl.train.engine.train_group`` with K agents of the same config
  (seeds 0..K-1), ``--frames`` frames each; aggregate frames/s = K x frames / the group's loop time.
- ``protocol``: the paper protocol's 70 jobs (the 7 ``conf/exp`` experiments x 10 seeds: one group,
  since they differ only in seed and map), ``--protocol-frames`` frames each; the time for
  7 x 10 x 200 000 frames is extrapolated from its aggregate rate (it varies over a run: more
  episode ends early on, greedy evaluations every 1000 frames throughout).
- ``PER sampler``: one minibatch draw and priority update for K agents: K TorchRL
  ``TensorDictPrioritizedReplayBuffer`` (C++ sum trees; what ``ReplayBufferEnsemble`` would hold)
  against one :class:`hopper_rl.agents.batched.BatchedPrioritizedSampler`.

Every run uses one torch thread. Besides wall-clock rates, each row gives the rate by the process's
CPU time (``time.process_time``), which is what a shared machine distorts least.

    python benchmarks/vectorized.py [--frames 3000] [--ks 1,4,16,64] [--protocol-frames 2000]
        [--out benchmarks/results/vectorized.md]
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
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from helpers import compose_cfg  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl.data import LazyTensorStorage, TensorDictPrioritizedReplayBuffer  # noqa: E402

from hopper_rl.agents.batched import BatchedPrioritizedSampler  # noqa: E402
from hopper_rl.config import PAPER_EXPERIMENTS  # noqa: E402
from hopper_rl.train.engine import Job, train_group  # noqa: E402
from hopper_rl.train.inputs import prepare  # noqa: E402

EXPERIMENTS = list(PAPER_EXPERIMENTS)
PROTOCOL_FRAMES = 7 * 10 * 200_000


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def single_seed(frames: int, work: Path) -> dict:
    from hopper_rl.train.engine import train

    cfg = compose_cfg("+exp=terrainB", "seed=0", f"collector.total_frames={frames}")
    c = time.process_time()
    s = train(cfg, work / "single", "single", prepare(cfg))
    cpu = time.process_time() - c
    return {"fps": s["frames_per_second"], "cpu_fps": frames / cpu}


def vectorised(exps: list[str], seeds: range, frames: int, work: Path) -> dict:
    jobs = []
    for exp in exps:
        for seed in seeds:
            cfg = compose_cfg(f"+exp={exp}", f"seed={seed}", f"collector.total_frames={frames}")
            jobs.append(Job(cfg, work / f"{exp}-{seed}", f"{exp}-{seed}", prepare(cfg)))
    c = time.process_time()
    summaries = train_group(jobs)
    cpu = time.process_time() - c  # includes building the group and saving its outputs
    k = len(jobs)
    return {"agents": k, "fps": summaries[0]["vectorized"]["aggregate_frames_per_second"],
            "cpu_fps": k * frames / cpu, "wall": summaries[0]["wall_seconds"]}


def sampler_costs(k: int, reps: int = 200) -> tuple[float, float]:
    """Microseconds (CPU) per learning step's PER draw + priority update for K agents."""
    size, batch = 20_000, 32
    buffers = []
    for seed in range(k):
        rb = TensorDictPrioritizedReplayBuffer(alpha=0.6, beta=0.4, eps=1e-6, storage=LazyTensorStorage(size),
                                               batch_size=batch, priority_key="td_error")
        rb.set_rng(torch.Generator().manual_seed(seed))
        rb.extend(TensorDict({"x": torch.zeros(size, 19)}, [size]))
        buffers.append(rb)
    c = time.process_time()
    for _ in range(reps):
        for rb in buffers:
            sample = rb.sample()
            sample.set("td_error", torch.rand(batch))
            rb.update_tensordict_priority(sample)
    theirs = (time.process_time() - c) / reps * 1e6
    mine = BatchedPrioritizedSampler(k, size, 0.6, 0.4, 1e-6)
    for slot in range(size):
        mine.extend(slot)
    data = torch.zeros(k, size, 19)
    c = time.process_time()
    for _ in range(reps):
        index, _ = mine.sample_from_uniform(torch.rand(k, batch), size)
        data.gather(1, index.unsqueeze(-1).expand(-1, -1, 19))
        mine.update_priority(index, torch.rand(k, batch))
    return theirs, (time.process_time() - c) / reps * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=3000)
    p.add_argument("--ks", default="1,4,16,64")
    p.add_argument("--protocol-frames", type=int, default=2000)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "vectorized.md")
    args = p.parse_args()
    torch.set_num_threads(1)
    load_before = uptime()
    rows, work = {}, Path(tempfile.mkdtemp(prefix="bench_vectorized_"))
    single = single_seed(args.frames, work)
    print(f"single run: {single}", flush=True)
    ks = [int(k) for k in args.ks.split(",")]
    for k in ks:
        rows[k] = vectorised(["terrainB"], range(k), args.frames, work / f"k{k}")
        print(f"K={k}: {rows[k]}", flush=True)
    protocol = vectorised(EXPERIMENTS, range(10), args.protocol_frames, work / "protocol")
    print(f"protocol: {protocol}", flush=True)
    samplers = {k: sampler_costs(k) for k in (16, 64)}
    print(f"samplers: {samplers}", flush=True)
    load_after = uptime()

    date = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Many seeds in one process (`hydra/launcher=vectorized`)", "",
        f"Measured {date} on `{platform.node()}` ({os.cpu_count()} cores), 1 torch thread, with",
        f"`python benchmarks/vectorized.py --frames {args.frames} --ks {args.ks} "
        f"--protocol-frames {args.protocol_frames}`.",
        "The machine was shared with other work: `uptime` before: `" + load_before + "`; after: `"
        + load_after + "`. Wall-clock rates are therefore low and noisy; the CPU-time rates",
        "(frames per second of this process's CPU time) are the steadier comparison.", "",
        "Paper agent (Double + Dueling + PER, Table 2), terrain B, one rover per agent, one update per frame.", "",
        "| run | agents | aggregate frames/s (wall) | x single-seed | aggregate frames/s (CPU time) | x single-seed |",
        "|---|---:|---:|---:|---:|---:|",
        f"| single run (`hopper_rl.train.engine.train`) | 1 | {single['fps']:,.0f} | 1.0 | "
        f"{single['cpu_fps']:,.0f} | 1.0 |",
    ]
    for k in ks:
        r = rows[k]
        lines.append(f"| vectorised | {k} | {r['fps']:,.0f} | {r['fps'] / single['fps']:.1f} | "
                     f"{r['cpu_fps']:,.0f} | {r['cpu_fps'] / single['cpu_fps']:.1f} |")
    est = PROTOCOL_FRAMES / protocol["fps"]
    est_cpu = PROTOCOL_FRAMES / protocol["cpu_fps"]
    lines += [
        "", "## The paper protocol: 7 experiments x 10 seeds x 200 000 frames", "",
        f"The 70 jobs form one group (they differ only in seed and map). Measured over "
        f"{args.protocol_frames} frames per agent: {protocol['fps']:,.0f} aggregate frames/s by the wall clock, "
        f"{protocol['cpu_fps']:,.0f} by CPU time.",
        f"Extrapolated to 14 000 000 frames in one process on one core: **{est / 60:.0f} min** at the "
        f"measured wall-clock rate, {est_cpu / 60:.0f} min of CPU time (goal: <= 20 min on this 2-core machine).",
        "This is an extrapolation from the start of training, not a full run.", "",
        "## Prioritized replay for K agents: one draw of 32 and one priority update", "",
        "| agents | K TorchRL prioritized buffers (us, CPU) | BatchedPrioritizedSampler (us, CPU) |",
        "|---:|---:|---:|",
    ]
    for k, (theirs, mine) in samplers.items():
        lines.append(f"| {k} | {theirs:,.0f} | {mine:,.0f} |")
    lines.append("")
    args.out.write_text("\n".join(lines))
    (args.out.with_suffix(".jsonl")).open("a").write(json.dumps({
        "date": date, "load_before": load_before, "load_after": load_after, "frames": args.frames,
        "single": single, "vectorised": rows, "protocol": protocol,
        "samplers_us": {str(k): v for k, v in samplers.items()}}) + "\n")
    print(args.out.read_text())


if __name__ == "__main__":
    main()
