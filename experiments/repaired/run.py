"""The §4 pilot (issue 22): each candidate's one vectorised sweep, 3 seeds x discrete and B x
200 000 frames, one Hydra command per candidate (candidates differ in more than one key, and
Hydra's multirun would cross them).

    nice -n 15 python experiments/repaired/run.py CANDIDATE [CANDIDATE ...] [--root multirun/repaired] [--resume]

Each command and its wall time are appended to ``ROOT/commands.jsonl``; ``score.py ROOT`` reads the
runs' ``summary.json``. Only existing config keys: the agent's learning reward, γ and width; never
``env.reward`` (the scored energy), and nothing from the oracle (it only scores).
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

# what the agent learns from: move_scale * env move reward - step_cost per move, its own goal / hazard
LR_G1 = "agent.learning_reward={move_scale:1.0,step_cost:0.001,goal:10.0,hazard:-5.0}"
LR_G099 = "agent.learning_reward={move_scale:1.0,step_cost:0.0,goal:1.0,hazard:-5.0}"
CANDIDATES: dict[str, list[str]] = {
    # γ = 1 on minus the energy (+ a 0.001 step cost that makes wandering worse than any route):
    # Q* is 10 - cost to go, whose action gaps do not shrink with the distance to the goal
    "h128_g1": ["agent.hidden=[128,128]", "agent.gamma=1.0", LR_G1],
    # γ = 0.99 with a goal of 1 (not 10): the discounted optimum is the min-energy route on all seven maps
    "h128_g099_goal1": ["agent.hidden=[128,128]", "agent.gamma=0.99", LR_G099],
    "h64_g1": ["agent.hidden=[64,64]", "agent.gamma=1.0", LR_G1],
    "h64_g099_goal1": ["agent.hidden=[64,64]", "agent.gamma=0.99", LR_G099],
    # width and γ alone, the environment's reward (its γ = 0.99 optimum is not min-energy on B)
    "h128_g099_env": ["agent.hidden=[128,128]", "agent.gamma=0.99"],
    # the paper's width (2 x 15) with either objective: the smallest change, and ~5x cheaper to train
    "h15_g1": ["agent.gamma=1.0", LR_G1],
    "h15_g099_goal1": ["agent.gamma=0.99", LR_G099],
}
BASE = ["+exp=discrete,terrainB", "seed=range(3)", "hydra/launcher=vectorized", "record.mode=off",
        "progress=false"]


def command(name: str, root: Path, resume: bool = False) -> list[str]:
    # resume=true: a group stopped by SIGTERM (a resumable checkpoint per job) goes on from its frame
    return [sys.executable, "-m", "hopper_rl.run", "-m", *BASE, *CANDIDATES[name], f"hydra.sweep.dir={root / name}",
            *(["resume=true"] if resume else [])]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("candidates", nargs="+", choices=sorted(CANDIDATES))
    ap.add_argument("--root", type=Path, default=Path("multirun/repaired"))
    ap.add_argument("--resume", action="store_true", help="continue the candidates' stopped groups")
    args = ap.parse_args(argv)
    args.root.mkdir(parents=True, exist_ok=True)
    for name in args.candidates:
        cmd = command(name, args.root, args.resume)
        t0 = time.time()
        rc = subprocess.call(cmd)
        with open(args.root / "commands.jsonl", "a") as f:
            f.write(json.dumps({"candidate": name, "command": shlex.join(["python", *cmd[1:]]), "rc": rc,
                                "wall_s": round(time.time() - t0, 1),
                                "finished": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())}) + "\n")


if __name__ == "__main__":
    main()
