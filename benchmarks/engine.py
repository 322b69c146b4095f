"""The one engine's speed against SB3's DQN, the fused engine it replaced and the TorchRL parts it is
built from, back to back in one run (a benchmark, not a test).

Rounds of: SB3 DQN (``benchmarks/peers/sb3_dqn.py``, Table 2's settings, its own uniform replay);
the engine (``hopper_rl.train.engine``) with the paper's agent and PER at K = 1 and K = 16 (frames
per second of one agent, and aggregate); with ``--baseline-src DIR``, the same two measurements
of the engine checked out in DIR (e.g. the fused, hand-differentiated engine at commit ad368da, run
from a ``git worktree``), so "before" and "after" share the machine and the minute. Rows are
medians over rounds; ratios are medians of same-round ratios (this VM's speed drifts by tens of
percent within a minute). Then the per-call cost of each TorchRL part the engine uses, stock
against the override (``hopper_rl.agents.group``), at K = 1.

    python benchmarks/engine.py [--frames 3000] [--repeats 3] [--baseline-src DIR] [--out FILE]
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

PAPER = ["+exp=discrete", "record.mode=off", "progress=false", "eval.every_frames=1000"]

ENGINE_RUN = """
import json, sys, tempfile, time
from pathlib import Path
import torch
torch.set_num_threads(1)
sys.path.insert(0, "tests")
from helpers import compose_cfg
from hopper_rl.train.inputs import prepare
try:
    from hopper_rl.train.engine import Job, train_group
except ImportError:  # the engine before it was renamed
    from hopper_rl.train.vectorized import Job, train_group
k, frames, overrides = int(sys.argv[1]), int(sys.argv[2]), json.loads(sys.argv[3])
tmp = Path(tempfile.mkdtemp())
jobs = []
for s in range(k):
    cfg = compose_cfg(*overrides, f"seed={s}", f"collector.total_frames={frames}")
    jobs.append(Job(cfg, tmp / f"j{s}", f"seed={s}", prepare(cfg)))
out = train_group(jobs)
print(json.dumps(out[0]["vectorized"]["aggregate_frames_per_second"]))
"""


def engine(src: Path, k: int, frames: int) -> float:
    """Aggregate frames/s of ``k`` agents in the engine checked out at ``src`` (a fresh process)."""
    r = subprocess.run([sys.executable, "-c", ENGINE_RUN, str(k), str(frames), json.dumps(PAPER)], cwd=src,
                       capture_output=True, text=True, env={"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"})
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    return float(r.stdout.strip().splitlines()[-1])


def sb3(frames: int) -> float:
    from helpers import compose_cfg

    from benchmarks.peers.gym_env import HopperGymEnv
    from benchmarks.peers.sb3_dqn import make_dqn
    from hopper_rl.terrain import make_terrain

    model = make_dqn(HopperGymEnv(make_terrain(compose_cfg("+exp=discrete").terrain)), 0, frames)
    t0 = time.perf_counter()
    model.learn(total_timesteps=frames, progress_bar=False)
    return frames / (time.perf_counter() - t0)


def per_call(fn, n: int = 2000) -> float:
    for _ in range(100):
        fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def parts_table() -> list[tuple[str, float, float]]:
    """(part, stock µs per call, ours µs per call) at K = 1, the paper's net and batch."""
    from helpers import compose_cfg
    from tensordict import TensorDict
    from torchrl.data import Categorical
    from torchrl.objectives import HardUpdate

    from hopper_rl.agents import make_actor, make_loss, make_optimizer, make_qnet
    from hopper_rl.agents.group import StackedQNet

    a = compose_cfg("agent=double_dueling").agent
    torch.manual_seed(0)
    qnet = StackedQNet([make_qnet(a, 8)], "relu")
    loss, updater = make_loss(a, make_actor(qnet, Categorical(4)), qnet)
    stock_updater = HardUpdate(loss, value_network_update_interval=300)
    b = 32
    obs, nobs = torch.randn(1, b, 8), torch.randn(1, b, 8)
    action, reward, discount, weight = torch.randint(0, 4, (1, b)), torch.randn(1, b), torch.full((1, b), 0.9), \
        torch.rand(1, b)
    td = TensorDict({"observation": obs, "action": action, "priority_weight": weight,
                     "next": {"observation": nobs, "reward": reward[..., None],
                              "terminated": torch.zeros(1, b, 1, dtype=torch.bool)}}, [1, b])
    rows = []
    rows.append(("HardUpdate.step (TorchRL) / GroupHardUpdate.step", per_call(stock_updater.step),
                 per_call(updater.step)))
    single = make_qnet(a, 8)
    stock_loss, _ = make_loss(a, make_actor(single, Categorical(4)))  # TorchRL's DQNLoss itself, one agent
    stock_td = td[0].clone()
    rows.append(("loss: DQNLoss.forward (one agent, TensorDict) / GroupDQNLoss.terms (K = 1, tensors)",
                 per_call(lambda: stock_loss(stock_td.clone(False))),
                 per_call(lambda: loss.terms(obs, action, reward, nobs, discount, weight))))
    six = make_qnet(a, 8)
    opt6 = torch.optim.RMSprop(six.parameters(), lr=0.0025, foreach=True)
    for p in six.parameters():
        p.grad = torch.zeros_like(p)
    opt1 = make_optimizer(a, loss)
    qnet.flat.grad = torch.zeros_like(qnet.flat)
    rows.append(("RMSprop.step: 6 tensors, foreach / one flat tensor", per_call(opt6.step), per_call(opt1.step)))
    return rows


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=3000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--baseline-src", type=Path, default=None)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "engine.md")
    args = p.parse_args()
    torch.set_num_threads(1)
    rounds = []
    for r in range(args.repeats):
        row = {"sb3": sb3(args.frames), "k1": engine(ROOT, 1, args.frames), "k16": engine(ROOT, 16, args.frames // 2)}
        if args.baseline_src:
            row["base_k1"] = engine(args.baseline_src, 1, args.frames)
            row["base_k16"] = engine(args.baseline_src, 16, args.frames // 2)
        rounds.append(row)
        print(f"round {r + 1}: " + ", ".join(f"{k} {v:.0f}" for k, v in row.items()), file=sys.stderr)
    med = {k: statistics.median(r[k] for r in rounds) for k in rounds[0]}
    ratio = lambda a, b: statistics.median(r[a] / r[b] for r in rounds)  # noqa: E731
    lines = [
        "# The engine against SB3 DQN and the fused engine it replaced",
        "",
        f"`python benchmarks/engine.py --frames {args.frames} --repeats {args.repeats}"
        + (" --baseline-src <worktree of the fused engine>" if args.baseline_src else "") + "`, "
        f"{datetime.datetime.now():%Y-%m-%d %H:%M}, {platform.processor() or platform.machine()}, one torch thread; "
        "the paper's agent (Double + dueling + PER, Table 2) on the discrete map; K = 16 runs half the frames.",
        "Medians over rounds; ratios are medians of same-round ratios.",
        "",
        "| | frames/s | vs SB3 (same round) |",
        "|---|---:|---:|",
        f"| SB3 DQN (uniform replay, its own) | {med['sb3']:.0f} | 1.00x |",
        f"| engine, K = 1, PER | {med['k1']:.0f} | {ratio('k1', 'sb3'):.2f}x |",
        f"| engine, K = 16, PER (aggregate) | {med['k16']:.0f} | {ratio('k16', 'sb3'):.2f}x |",
    ]
    if args.baseline_src:
        lines += [
            f"| fused engine (before), K = 1, PER | {med['base_k1']:.0f} | {ratio('base_k1', 'sb3'):.2f}x |",
            f"| fused engine (before), K = 16, PER (aggregate) | {med['base_k16']:.0f} | "
            f"{ratio('base_k16', 'sb3'):.2f}x |",
            "",
            f"Engine time per frame / fused engine's: K = 1 {1 / ratio('k1', 'base_k1'):.2f}x, "
            f"K = 16 {1 / ratio('k16', 'base_k16'):.2f}x (same-round ratios).",
        ]
    lines += ["", "Rounds: " + "; ".join(", ".join(f"{k} {v:.0f}" for k, v in r.items()) for r in rounds), "",
              "## Per-call cost of the TorchRL parts, stock and overridden (K = 1, µs, this run)", "",
              "| part: stock / ours | stock | ours |", "|---|---:|---:|"]
    for name, stock, ours in parts_table():
        lines.append(f"| {name} | {stock:.1f} | {ours:.1f} |")
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
