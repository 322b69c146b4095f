"""Frames/s of the TorchRL pipeline (``hopper_rl.train.loop.train``) against a bare plain-torch loop
doing the same environment steps and learning steps (not a test).

The bare loop uses the same tables, network, optimiser, minibatch size, updates per batch and
target copies, with a plain tensor ring buffer and uniform sampling; it computes the same Double-
or plain-DQN target. So the difference is what TorchRL's Collector, TensorDict replay buffer,
DQNLoss (functional parameter swaps) and EGreedy module cost on top. Uniform replay only: the bare
loop has no sum tree.

    python benchmarks/pipeline_overhead.py [--frames 20000] [--out benchmarks/results/pipeline_overhead.md]
"""

from __future__ import annotations

import argparse
import copy
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from helpers import compose_cfg  # noqa: E402

from hopper_rl.agents import make_optimizer, make_qnet  # noqa: E402
from hopper_rl.agents.loss import OPTIMIZERS  # noqa: E402
from hopper_rl.env import make_env  # noqa: E402
from hopper_rl.terrain import make_terrain  # noqa: E402
from hopper_rl.train.loop import train  # noqa: E402

CONFIGS = {
    "paper agent, uniform replay (1 rover, 1 update per frame)": ["agent=double_dueling", "replay=uniform"],
    "agent=fast (256 rovers, 8 updates of 1024 per batch)": ["agent=fast", "eval.stop_when_stable=0"],
}


def bare_loop(cfg, frames: int) -> float:
    """frames/s of the same work without TorchRL."""
    torch.manual_seed(0)
    terrain = make_terrain(cfg.terrain)
    env = make_env(cfg.env, terrain, seed=0)
    a = cfg.agent
    n, obs_table = env.batch_size[0], env.observations
    qnet = make_qnet(a, obs_table.shape[1], terrain.levels.size)
    target = copy.deepcopy(qnet)
    opt = OPTIMIZERS[a.optimizer](qnet.parameters(), lr=float(a.lr))
    size, batch, gamma = int(cfg.replay.size), int(a.batch_size), float(a.gamma)
    buf_s = torch.zeros(size, dtype=torch.long)
    buf_a, buf_n = torch.zeros_like(buf_s), torch.zeros_like(buf_s)
    buf_r, buf_t = torch.zeros(size), torch.zeros(size, dtype=torch.bool)
    ptr, filled, updates = 0, 0, 0
    state = env._draw_starts(n)
    steps = torch.zeros(n, dtype=torch.long)
    t0 = time.perf_counter()
    done_frames = 0
    while done_frames < frames:
        eps = max(float(a.eps_end), 1.0 - (1.0 - float(a.eps_end)) * updates / int(a.eps_anneal_steps))
        with torch.no_grad():
            act = qnet(obs_table[state]).argmax(-1)
        explore = torch.rand(n) < eps
        act = torch.where(explore, torch.randint(4, (n,)), act)
        nxt, rew, term = env.transition(state, act)
        idx = (torch.arange(n) + ptr) % size
        buf_s[idx], buf_a[idx], buf_n[idx], buf_r[idx], buf_t[idx] = state, act, nxt, rew, term
        ptr, filled = (ptr + n) % size, min(size, filled + n)
        steps += 1
        done = term | (steps >= env.max_steps)
        state = torch.where(done, env._draw_starts(n), nxt)
        steps = torch.where(done, 0, steps)
        done_frames += n
        if filled >= max(int(a.learning_starts), batch):
            for _ in range(int(a.updates_per_batch)):
                j = torch.randint(filled, (batch,))
                s, ac, ns, r, t = buf_s[j], buf_a[j], buf_n[j], buf_r[j], buf_t[j]
                q = qnet(obs_table[s]).gather(-1, ac.unsqueeze(-1)).squeeze(-1)
                with torch.no_grad():
                    qn = target(obs_table[ns])
                    choose = qnet(obs_table[ns]) if a.double else qn
                    y = r + gamma * (~t).float() * qn.gather(-1, choose.argmax(-1, keepdim=True)).squeeze(-1)
                loss = (q - y).pow(2).sum() if a.get("loss_reduction", "mean") == "sum" else (q - y).pow(2).mean()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                updates += 1
                if updates % int(a.target_update_interval) == 0:
                    target.load_state_dict(qnet.state_dict())
    return done_frames / (time.perf_counter() - t0)


def torchrl_loop(cfg) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        s = train(cfg, Path(tmp))
    return s["frames_per_second"]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=20000)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    _ = make_optimizer  # the pipeline's optimiser factory; the bare loop uses the same classes
    lines = ["| configuration | TorchRL pipeline frames/s | bare loop frames/s | TorchRL time per frame / bare |",
             "|---|---:|---:|---:|"]
    for name, overrides in CONFIGS.items():
        cfg = compose_cfg(*overrides, f"collector.total_frames={args.frames}", "eval.every_frames=100000000")
        ours = torchrl_loop(cfg)
        bare = bare_loop(cfg, args.frames)
        lines.append(f"| {name} | {ours:,.0f} | {bare:,.0f} | {bare / ours:.2f}x |")
        print(lines[-1], flush=True)
    # The paper's full configuration (prioritized replay, no bare equivalent) and torch's threads
    faithful = ["agent=double_dueling", "replay=prioritized"]
    lines += ["", "| paper's configuration (Double + Dueling + PER, 1 rover) | frames/s |", "|---|---:|"]
    for threads in (1, 2):
        torch.set_num_threads(threads)
        cfg = compose_cfg(*faithful, f"collector.total_frames={args.frames}", "eval.every_frames=1000")
        lines.append(f"| torch threads = {threads} | {torchrl_loop(cfg):,.0f} |")
        print(lines[-1], flush=True)
    torch.set_num_threads(1)
    text = "\n".join(lines)
    if args.out:
        args.out.write_text(f"# TorchRL pipeline against a bare loop\n\nMeasured {time.strftime('%Y-%m-%d')}, "
                            f"{args.frames} frames each, 1 torch thread.\n\n{text}\n")
    print(text)


if __name__ == "__main__":
    main()
