"""Frames/s of the paper's agent through the TorchRL pipeline (``hopper_rl.train.loop.train``), against
Stable-Baselines3's DQN and a bare plain-torch loop, back to back in one run (not a test).

Everything uses the paper's settings (Table 2: batch 32, memory 20 000, RMSprop 0.0025, 8-15-15-4
ReLU net, one rover, one update per frame, target copy every 300 steps) on the discrete map, one
torch thread, ``--frames`` frames per measurement, ``--repeats`` rounds; each row is the median.

- ``paper agent, PER``: Double + Dueling + prioritized replay (the paper's full agent) via train().
- ``paper agent, uniform``: the same with uniform replay: the pipeline the bare loop mirrors.
- ``bare loop, uniform``: the same environment tables, network, optimiser, minibatch, Double DQN
  target and target copies, with a plain tensor ring buffer and uniform sampling (no sum tree).
- ``SB3 DQN``: ``benchmarks/peers/sb3_dqn.py``'s DQN with the paper's settings (uniform replay; SB3
  has no prioritized replay) on the Gymnasium version of the same MDP.
- ``TorchRL DQNTrainer``: ``torchrl.trainers.algorithms.DQNTrainer`` driving the same collector,
  loss, replay memory, optimiser, target updater and ε module (the loop the issue asked us to
  evaluate), PER.
- ``fused engine, PER`` / ``uniform``: the same agent in ``hopper_rl.train.engine`` with one agent.
  The rows in ``benchmarks/results/pipeline_overhead.md`` were measured on the fused engine with a
  hand-written backward pass, since replaced by the autograd engine (``benchmarks/engine.py``
  measures that one against SB3 and the fused engine); rerunning this script measures the engine
  that ships under the old row names.
- ``TorchRL Collector + PER replay only``: the TorchRL pipeline's first step alone: the same
  Collector (one frame per batch, the ε-greedy policy) extending the same prioritized TensorDict
  replay memory, with no learning: a floor under the TorchRL pipeline's time per frame.
- recording on/off: train() with ``record.mode=save`` against ``off`` (paper agent, PER), and the
  same for the fused engine.

The goals table under the results (issue 10 §2) is computed from the rounds: per-round ratios
(fused engine PER / SB3 in the same round), medians, and whether each goal is met.

    python benchmarks/pipeline_overhead.py [--frames 3000] [--repeats 3] [--out benchmarks/results/pipeline_overhead.md]
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from helpers import compose_cfg  # noqa: E402

from hopper_rl.agents import make_qnet  # noqa: E402
from hopper_rl.agents.loss import OPTIMIZERS  # noqa: E402
from hopper_rl.env import make_env  # noqa: E402
from hopper_rl.terrain import make_terrain  # noqa: E402
from hopper_rl.train.build import build, make_collector  # noqa: E402
from hopper_rl.train.inputs import prepare  # noqa: E402
from hopper_rl.train.loop import train  # noqa: E402

PAPER = ["agent=double_dueling", "eval.every_frames=1000"]


def bare_loop(frames: int) -> float:
    """frames/s of the same work without TorchRL (uniform replay)."""
    cfg = compose_cfg(*PAPER, "replay=uniform")
    torch.manual_seed(0)
    terrain = make_terrain(cfg.terrain)
    env = make_env(cfg.env, terrain, seed=0)
    a = cfg.agent
    obs_table = env.observations
    qnet = make_qnet(a, obs_table.shape[1], terrain.levels.size)
    target = copy.deepcopy(qnet)
    opt = OPTIMIZERS[a.optimizer](qnet.parameters(), lr=float(a.lr))
    size, batch, gamma = int(cfg.replay.size), int(a.batch_size), float(a.gamma)
    buf_s = torch.zeros(size, dtype=torch.long)
    buf_a, buf_n = torch.zeros_like(buf_s), torch.zeros_like(buf_s)
    buf_r, buf_t = torch.zeros(size), torch.zeros(size, dtype=torch.bool)
    ptr, filled, updates = 0, 0, 0
    start = terrain.index(terrain.start)
    state = torch.tensor([start])
    steps = torch.zeros(1, dtype=torch.long)
    t0 = time.perf_counter()
    for _ in range(frames):
        eps = max(float(a.eps_end), 1.0 - (1.0 - float(a.eps_end)) * updates / int(a.eps_anneal_steps))
        with torch.no_grad():
            act = qnet(obs_table[state]).argmax(-1)
        if torch.rand(()) < eps:
            act = torch.randint(4, (1,))
        nxt, rew, term = env.transition(state, act)
        buf_s[ptr], buf_a[ptr], buf_n[ptr], buf_r[ptr], buf_t[ptr] = state, act, nxt, rew, term
        ptr, filled = (ptr + 1) % size, min(size, filled + 1)
        steps += 1
        done = term | (steps >= env.max_steps)
        state = torch.where(done, start, nxt)
        steps = torch.where(done, 0, steps)
        if filled >= max(int(a.learning_starts), batch):
            j = torch.randint(filled, (batch,))
            s, ac, ns, r, t = buf_s[j], buf_a[j], buf_n[j], buf_r[j], buf_t[j]
            q = qnet(obs_table[s]).gather(-1, ac.unsqueeze(-1)).squeeze(-1)
            with torch.no_grad():
                qn = target(obs_table[ns])
                choose = qnet(obs_table[ns])
                y = r + gamma * (~t).float() * qn.gather(-1, choose.argmax(-1, keepdim=True)).squeeze(-1)
            loss = (q - y).pow(2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            updates += 1
            if updates % int(a.target_update_interval) == 0:
                target.load_state_dict(qnet.state_dict())
    return frames / (time.perf_counter() - t0)


def pipeline(frames: int, *overrides: str) -> float:
    cfg = compose_cfg(*PAPER, f"collector.total_frames={frames}", *overrides)
    with tempfile.TemporaryDirectory() as tmp:
        return train(cfg, Path(tmp))["frames_per_second"]


def fused(frames: int, *overrides: str) -> float:
    """frames/s of the vectorised engine's loop with one agent (what ``aggregate_frames_per_second`` times)."""
    from hopper_rl.train.engine import Job, train_group

    cfg = compose_cfg(*PAPER, f"collector.total_frames={frames}", *overrides)
    with tempfile.TemporaryDirectory() as tmp:
        (summary,) = train_group([Job(cfg, Path(tmp) / "run", "run", prepare(cfg))])
    return summary["vectorized"]["aggregate_frames_per_second"]


def sb3(frames: int) -> float:
    from benchmarks.peers.gym_env import HopperGymEnv
    from benchmarks.peers.sb3_dqn import make_dqn

    model = make_dqn(HopperGymEnv(make_terrain(compose_cfg().terrain)), 0, frames)
    t0 = time.perf_counter()
    model.learn(total_timesteps=frames, progress_bar=False)
    return frames / (time.perf_counter() - t0)


def dqn_trainer(frames: int) -> float:
    """TorchRL's DQNTrainer over our parts (PER; its own hooks extend, sample and update priorities)."""
    from torchrl.trainers.algorithms import DQNTrainer

    cfg = compose_cfg(*PAPER, "replay=prioritized", f"collector.total_frames={frames}")
    torch.manual_seed(0)
    parts = build(cfg, prepare(cfg))
    collector = make_collector(parts, frames)
    trainer = DQNTrainer(collector=collector, total_frames=frames, frame_skip=1, optim_steps_per_batch=1,
                         loss_module=parts.loss, optimizer=parts.optim, logger=None, clip_grad_norm=False,
                         progress_bar=False, seed=0, save_trainer_interval=10**9, log_interval=10**9,
                         replay_buffer=parts.buffer, batch_size=int(cfg.agent.batch_size), enable_logging=False,
                         log_rewards=False, target_net_updater=parts.target_updater, greedy_module=parts.explore)
    t0 = time.perf_counter()
    trainer.train()
    fps = frames / (time.perf_counter() - t0)
    collector.shutdown()
    return fps


def collector_only(frames: int) -> float:
    """frames/s of the TorchRL pipeline's collect-and-store step alone (PER memory, no learning)."""
    cfg = compose_cfg(*PAPER, "replay=prioritized", f"collector.total_frames={frames}")
    torch.manual_seed(0)
    parts = build(cfg, prepare(cfg))
    collector = make_collector(parts, frames)
    t0 = time.perf_counter()
    for batch in collector:  # as hopper_rl.train.loop.run_loop's first line
        parts.buffer.extend(batch.select(*parts.keys).reshape(-1))
    fps = frames / (time.perf_counter() - t0)
    collector.shutdown()
    return fps


# (engine, recording off row, recording on row): the recording table and the goals table read these
RECORDING_PAIRS = (("TorchRL pipeline", "paper agent, PER", "paper agent, PER, recording on"),
                   ("fused engine", "fused engine, PER", "fused engine, PER, recording on"))
RECORDING_ROWS = tuple(row for _, off, on in RECORDING_PAIRS for row in (off, on))


ROUNDS: list[str] = []  # every measurement, in the order run (written under the tables)
VALUES: dict[str, list[float]] = {}  # every row's measurements, round by round


def median_of(repeats: int, runs: dict[str, Callable[[], float]]) -> dict[str, float]:
    """Round-robin: each round runs every measurement once, so load changes hit all alike."""
    values: dict[str, list[float]] = VALUES
    values.update({k: [] for k in runs})
    for r in range(repeats):
        for name, run in runs.items():
            values[name].append(run())
            ROUNDS.append(f"round {r + 1}: {name}: {values[name][-1]:,.0f} frames/s")
            print(ROUNDS[-1], flush=True)
    return {k: statistics.median(v) for k, v in values.items()}


def same_round(a: str, b: str) -> list[float]:
    """Row ``a``'s frames/s over row ``b``'s, round by round (the measurements closest in time)."""
    return [x / y for x, y in zip(VALUES[a], VALUES[b], strict=True)]


def recording_change(off: str, on: str) -> float:
    """Time per frame with recording on against off, median of the same-round ratios, minus 1."""
    return statistics.median(same_round(off, on)) - 1


def goals(fps: dict[str, float]) -> str:
    """Issue 10 §2's goals against this run: medians and same-round ratios, each marked met or not."""
    def listed(ratios: list[float]) -> str:
        return ", ".join(f"{r:.2f}" for r in ratios)

    fused_per, sb3_fps = fps["fused engine, PER"], fps["SB3 DQN"]
    low, high = min(VALUES["fused engine, PER"]), max(VALUES["fused engine, PER"])
    per_ratio = statistics.median(same_round("fused engine, PER", "SB3 DQN"))
    uni_ratio = statistics.median(same_round("fused engine, uniform", "SB3 DQN"))
    pipe_cost = statistics.median(same_round("bare loop, uniform", "paper agent, PER"))  # time per frame ratio
    fused_cost = statistics.median(same_round("bare loop, uniform", "fused engine, PER"))
    floor_cost = statistics.median(same_round("bare loop, uniform", "TorchRL Collector + PER replay only"))
    rec = {engine: recording_change(off, on) for engine, off, on in RECORDING_PAIRS}

    def met(ok: bool) -> str:
        return "**met**" if ok else "**not met**"

    lines = [
        "## Against the goals of issue 10 §2 (computed from the rounds above)",
        "",
        "| goal | measured in this run | |",
        "|---|---|---|",
        f"| ≥ 1 500 frames/s on one core, paper agent (PER) | fused engine {fused_per:,.0f} (median; rounds "
        f"{low:,.0f}–{high:,.0f}) | {met(fused_per >= 1500)} |",
        f"| ≥ 2× SB3 DQN in the same run | fused engine with PER {per_ratio:.2f}× (median of same-round ratios: "
        f"{listed(same_round('fused engine, PER', 'SB3 DQN'))}); uniform {uni_ratio:.2f}×; medians "
        f"{fused_per:,.0f} / {sb3_fps:,.0f} | {met(per_ratio >= 2.0)} (PER) |",
        f"| TorchRL pipeline time per frame ≤ 1.3× the bare loop | TorchRL pipeline (Collector, TensorDict PER "
        f"replay, DQNLoss) {pipe_cost:.2f}×; its Collector + replay extend alone {floor_cost:.2f}×; fused "
        f"engine {fused_cost:.2f}× | {met(pipe_cost <= 1.3)} for the TorchRL pipeline, {met(fused_cost <= 1.3)} "
        "for the fused engine |",
        "| recording on vs off ≤ 10 % | time per frame, on / off, median of same-round ratios: "
        + ", ".join(f"{engine} {100 * change:+.1f} %" for engine, change in rec.items())
        + f" | {met(max(rec.values()) <= 0.10)} |",
    ]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=3000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--recording-out", type=Path, default=None)
    p.add_argument("--recording-only", action="store_true",
                   help="only the four recording on/off rows (more rounds in the same time)")
    args = p.parse_args()
    torch.set_num_threads(1)
    n = args.frames
    load_before = os.getloadavg()
    # SB3 and the fused engine run back to back (their ratio is the headline; this VM's speed
    # drifts by tens of percent within a minute, so measurements far apart in a round compare worse)
    rows_to_run = {
        "SB3 DQN": lambda: sb3(n),
        "fused engine, PER": lambda: fused(n, "replay=prioritized", "record.mode=off"),
        "fused engine, uniform": lambda: fused(n, "replay=uniform", "record.mode=off"),
        "fused engine, PER, recording on": lambda: fused(n, "replay=prioritized", "record.mode=save"),
        "bare loop, uniform": lambda: bare_loop(n),
        "paper agent, PER": lambda: pipeline(n, "replay=prioritized", "record.mode=off"),
        "paper agent, PER, recording on": lambda: pipeline(n, "replay=prioritized", "record.mode=save"),
        "paper agent, uniform": lambda: pipeline(n, "replay=uniform", "record.mode=off"),
        "TorchRL Collector + PER replay only": lambda: collector_only(n),
        "TorchRL DQNTrainer, PER": lambda: dqn_trainer(n),
    }
    if args.recording_only:
        rows_to_run = {k: v for k, v in rows_to_run.items() if k in RECORDING_ROWS}
    fps = median_of(args.repeats, rows_to_run)
    load_after = os.getloadavg()
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    when = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
    flags = " --recording-only" if args.recording_only else ""
    head = (f"Measured {when} with `python benchmarks/pipeline_overhead.py "
            f"--frames {n} --repeats {args.repeats}{flags}`: {n} frames per measurement, {args.repeats} rounds "
            f"(each round runs every row once, back to back), median shown; 1 torch thread, {os.cpu_count()} cores. "
            f"Load average (1 min) {load_before[0]:.1f} before, {load_after[0]:.1f} after (`uptime`: {uptime})"
            + ("; the machine was shared with other jobs, so absolute numbers are low and only the ratios "
               "within this run compare.\n" if max(load_before[0], load_after[0]) > 1.5 else
               "; no other job was running.\n"))
    rounds = "\n\nEvery round, in the order run:\n\n```\n" + "\n".join(ROUNDS) + "\n```\n"
    table = ""
    if not args.recording_only:
        sb3_fps, bare = fps["SB3 DQN"], fps["bare loop, uniform"]
        rows = ["| configuration | frames/s | vs SB3 DQN | time per frame / bare loop |", "|---|---:|---:|---:|"]
        names = ("paper agent, PER", "paper agent, uniform", "bare loop, uniform", "SB3 DQN",
                 "TorchRL DQNTrainer, PER", "TorchRL Collector + PER replay only", "fused engine, PER",
                 "fused engine, uniform")
        for name in names:
            rows.append(f"| {name} | {fps[name]:,.0f} | {fps[name] / sb3_fps:.2f}x | {bare / fps[name]:.2f}x |")
        table = "\n".join(rows) + "\n\n" + goals(fps)
        print(table)
    rec_rows = ["| engine | record.mode=off frames/s | record.mode=save frames/s | time per frame, save vs off |",
                "|---|---:|---:|---:|"]
    for engine, off, on in RECORDING_PAIRS:
        rec_rows.append(f"| {engine} | {fps[off]:,.0f} | {fps[on]:,.0f} | {100 * recording_change(off, on):+.1f} % |")
    rec = "\n".join(rec_rows) + (f"\n\n(frames/s: medians of {args.repeats} rounds; time per frame: median of the "
                                 "same-round ratios; the paper agent with PER)")
    print(rec)
    if args.out and table:
        args.out.write_text(f"# The paper's agent: TorchRL pipeline, SB3 DQN, bare loop\n\n{head}\n{table}{rounds}")
    if args.recording_out:
        args.recording_out.write_text(f"# Recording on/off, the paper's configuration\n\n{head}\n{rec}{rounds}")


if __name__ == "__main__":
    main()
