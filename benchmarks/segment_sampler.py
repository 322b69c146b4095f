"""Cost of prioritized sampling by equal priority segments (``replay.sampling=segments``) against
TorchRL's independent draws (not a test).

One learning step's replay work at the paper's settings: sample a minibatch of 32 from a full
memory of 20 000 transitions, then write 32 new priorities (``update_tensordict_priority``),
plus one new transition per frame. ``segments`` mirrors every priority write into its own pair of
TorchRL segment trees (TorchRL keeps its own private), so its writes cost more.

    python benchmarks/segment_sampler.py [--steps 3000] [--out benchmarks/results/segment_sampler.md]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import torch
from tensordict import TensorDict

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from helpers import compose_cfg  # noqa: E402

from hopper_rl.agents import make_replay  # noqa: E402


def _time(sampling: str, steps: int) -> float:
    cfg = compose_cfg(f"replay.sampling={sampling}").replay
    rb = make_replay(cfg, batch_size=32, seed=0)
    n = int(cfg.size)
    rb.extend(TensorDict({"obs": torch.rand(n, 8), "td_error": torch.rand(n)}, [n]))
    one = TensorDict({"obs": torch.rand(1, 8)}, [1])
    for _ in range(50):  # warm-up
        b = rb.sample()
        rb.update_tensordict_priority(b.set("td_error", torch.rand(32)))
    t0 = time.perf_counter()
    for _ in range(steps):
        rb.extend(one)
        b = rb.sample()
        rb.update_tensordict_priority(b.set("td_error", torch.rand(32)))
    return (time.perf_counter() - t0) / steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    rows = []
    for sampling in ("independent", "segments", "independent", "segments"):  # interleaved: load drifts
        rows.append((sampling, _time(sampling, args.steps)))
    best = {s: min(t for k, t in rows if k == s) for s in ("independent", "segments")}
    lines = [
        "# Prioritized sampling: equal priority segments vs TorchRL's independent draws",
        "",
        f"Measured {datetime.date.today()} on {platform.machine()}, 1 torch thread, torch {torch.__version__}, "
        f"{os.cpu_count()} CPUs shared with other jobs (`uptime`: {load}).",
        "",
        f"Command: `python benchmarks/segment_sampler.py --steps {args.steps}`. One learning step's replay work:",
        "add 1 transition, sample 32 of 20 000, write 32 priorities.",
        "",
        "| replay.sampling | µs per step (best of 2) | runs |",
        "|---|---:|---|",
    ]
    for s in ("independent", "segments"):
        lines.append(f"| {s} | {best[s]:.0f} | {', '.join(f'{t:.0f}' for k, t in rows if k == s)} |")
    lines += ["", f"segments / independent: {best['segments'] / best['independent']:.2f}x", ""]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
