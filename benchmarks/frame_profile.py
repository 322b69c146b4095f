"""Where a frame goes in the one engine: cProfile over a training run, its time split into the parts
of the loop (a benchmark, not a test).

The paper's agent (Double + dueling + PER, Table 2) on the discrete map at K = 1 and K = 16, one
torch thread. Each part is the cumulative time of the function that does it (``pstats``), per
frame of one agent; "rest of the loop" is the loop's own time less its parts. cProfile's own cost
falls on every Python call, so the Python-heavy parts read high and the totals are slower than
``benchmarks/engine.py``'s frames/s; the shares, not the absolute numbers, are what this is for.

    python benchmarks/frame_profile.py [--frames 20000] [--agents 1,16] [--out FILE]
"""

from __future__ import annotations

import argparse
import cProfile
import datetime
import os
import platform
import pstats
import sys
import tempfile
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

PAPER = ["+exp=discrete", "record.mode=off", "progress=false", "eval.every_frames=1000"]

# (label, file suffix, function name): the loop's parts, the functions that do them. The update
# (``Learners.learn``) is split into its own calls below it; "the update, rest" is what is left.
PARTS: list[tuple[str, str, str]] = [
    ("random draws (one tensor per frame)", "train/engine.py", "draws"),
    ("act: Q forward + ε-greedy (EGreedyModule's rule)", "train/engine.py", "act"),
    ("environment step (HopperEnv's rules, batched)", "train/engine.py", "step"),
    ("replay add (TorchRL storage + sum tree)", "train/engine.py", "store"),
    ("update: replay sample (PER sampler)", "agents/group.py", "sample_from"),
    ("update: loss terms (GroupDQNLoss, forward)", "agents/group.py", "terms"),
    ("update: backward (autograd)", "torch/_tensor.py", "backward"),
    ("update: optimizer step (torch.optim)", "torch/optim/optimizer.py", "wrapper"),
    ("update: priority update (sum tree)", "agents/group.py", "update_priority"),
    ("update: target network (HardUpdate)", "agents/group.py", "step"),
    ("episode bookkeeping (track)", "train/engine.py", "track"),
    ("greedy evaluation (every 1 000 frames)", "train/engine.py", "evaluate"),
]
LOOP = ("train/engine.py", "loop")
LEARN = ("train/engine.py", "learn")


def cumtime(stats: pstats.Stats, suffix: str, name: str) -> float:
    """Cumulative seconds of the function ``name`` defined in a file ending with ``suffix``: the largest
    if several match (one wrapping another, e.g. the replay's ``update_priority`` calling its
    sampler's, counts once)."""
    return max((ct for (file, _line, func), (_cc, _nc, _tt, ct, _callers) in stats.stats.items()
                if func == name and file.endswith(suffix)), default=0.0)


def profile(k: int, frames: int) -> tuple[float, list[tuple[str, float]]]:
    """Train ``k`` agents for ``frames`` frames each under cProfile: (µs per agent-frame in the loop,
    [(part, µs per agent-frame)])."""
    from helpers import compose_cfg

    from hopper_rl.train.engine import Job, train_group
    from hopper_rl.train.inputs import prepare

    tmp = Path(tempfile.mkdtemp())
    jobs = []
    for s in range(k):
        cfg = compose_cfg(*PAPER, f"seed={s}", f"collector.total_frames={frames}")
        jobs.append(Job(cfg, tmp / f"j{s}", f"seed={s}", prepare(cfg)))
    prof = cProfile.Profile()
    prof.enable()
    train_group(jobs)
    prof.disable()
    st = pstats.Stats(prof)
    per = 1e6 / (k * frames)
    loop = cumtime(st, *LOOP)
    parts = [(label, cumtime(st, suffix, name)) for label, suffix, name in PARTS]
    learn = cumtime(st, *LEARN)
    in_learn = sum(t for label, t in parts if label.startswith("update:"))
    parts.insert(next(i for i, (lb, _) in enumerate(parts) if lb.startswith("update:")),
                 ("the update, rest (dedup, bookkeeping, indexing)", max(learn - in_learn, 0.0)))
    # evaluate and learn are called from the loop; track/step/... too: the loop's own remainder
    parts.append(("rest of the loop (Python control, indexing)", max(loop - sum(t for _, t in parts), 0.0)))
    return loop * per, [(label, t * per) for label, t in parts]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=20_000)
    p.add_argument("--agents", default="1,16")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "frame_profile.md")
    a = p.parse_args()
    torch.set_num_threads(1)
    ks = [int(k) for k in a.agents.split(",")]
    results = {k: profile(k, a.frames) for k in ks}
    load = os.getloadavg()
    lines = [
        "# Where a frame goes in the one engine (cProfile)",
        "",
        f"`python benchmarks/frame_profile.py --frames {a.frames} --agents {a.agents}`, "
        f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, {platform.machine()}, "
        f"one torch thread, load average {load[0]:.1f} (the machine was shared). The paper's agent "
        "(Double + dueling + PER) on the discrete map, µs per frame of one agent under cProfile (whose own "
        "cost inflates Python-heavy parts: read the shares).",
        "",
        "| part | " + " | ".join(f"K = {k}: µs/frame | share" for k in ks) + " |",
        "|---|" + "---:|---:|" * len(ks),
    ]
    labels = [label for label, _ in results[ks[0]][1]]
    for i, label in enumerate(labels):
        cells = []
        for k in ks:
            total, parts = results[k]
            cells += [f"{parts[i][1]:.1f}", f"{100 * parts[i][1] / total:.0f} %"]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines.append("| **the loop, total** | " + " | ".join(f"**{results[k][0]:.1f}** | 100 %" for k in ks) + " |")
    lines += ["", "Per-call costs of the TorchRL parts, stock against the overrides, are in "
              "[`engine.md`](engine.md)."]
    a.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
