"""Env steps per second of the batched HopperEnv at N = 1, 64, 1024, 16384 rovers (not a test).

Three levels of the same step, random actions, on the 30 x 30 discrete map, 1 torch thread:

- ``raw``: ``HopperEnv.transition`` plus the observation gather and the step cap, on tensors;
- ``_step``: the environment's TorchRL ``_step`` (builds the output TensorDict);
- ``torchrl``: ``env.step_and_maybe_reset``, the public call a TorchRL collector makes (spec
  checks, ``step_mdp``, partial resets of finished rovers).

    python benchmarks/env_speed.py [--seconds 2] [--out benchmarks/results/env_speed.md]
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import torch

from hopper_rl.env import HopperEnv
from hopper_rl.terrain import discrete


def _time(fn, n_envs: int, seconds: float) -> float:
    fn()  # warm-up
    iters, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds:
        for _ in range(10):
            fn()
        iters += 10
    return iters * n_envs / elapsed


def measure(n: int, seconds: float) -> dict[str, float]:
    env = HopperEnv(discrete(), num_envs=n, max_steps=200, start_mode="random", seed=0)
    g = torch.Generator().manual_seed(0)
    td = env.reset()

    def raw():
        a = torch.randint(4, (n,), generator=g)
        s, r, term = env.transition(env.state, a)
        env.steps += 1
        trunc = env.steps >= env.max_steps
        done = term | trunc
        env.state = torch.where(done, env._start, s)
        env.steps.masked_fill_(done, 0)
        return env.observations[env.state], r

    def inner():
        td.set("action", torch.randint(4, (n,), generator=g))
        return env._step(td)

    state = {"td": env.reset()}

    def public():
        t = state["td"]
        t.set("action", torch.randint(4, (n,), generator=g))
        _, state["td"] = env.step_and_maybe_reset(t)

    return {"raw": _time(raw, n, seconds), "_step": _time(inner, n, seconds),
            "torchrl": _time(public, n, seconds)}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    rows = []
    for n in (1, 64, 1024, 16384):
        m = measure(n, args.seconds)
        rows.append(f"| {n} | {m['raw']:.3g} | {m['_step']:.3g} | {m['torchrl']:.3g} |")
        print(rows[-1], flush=True)
    table = "\n".join(
        ["| rovers N | raw step (env steps/s) | `_step` | `step_and_maybe_reset` |",
         "|---:|---:|---:|---:|", *rows]
    )
    header = (f"Measured {time.strftime('%Y-%m-%d')} on {platform.processor() or platform.machine()}, "
              f"{torch.get_num_threads()} torch thread, torch {torch.__version__}.\n\n")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("# Batched environment speed\n\n" + header + table + "\n")
    print(table)


if __name__ == "__main__":
    main()
