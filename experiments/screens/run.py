"""Issue 22 §2's screens: readings of the paper never screened, each against today's defaults.

    # train what is missing, then write the tables (defaults: both maps, 10 seeds x 200 000 frames)
    python experiments/screens/run.py [--screens tutorial,init,...] [--exps discrete,terrainB] \
        [--seeds 10] [--frames 200000] [--root multirun/screens] [--out experiments/screens/README.md]
    python experiments/screens/run.py --report-only ...   # only the tables, from the runs there

Each condition (a list of overrides) is one vectorised sweep per map,
``python -m hopper_rl.run -m +exp=EXP seed='range(N)' OVERRIDES collector.total_frames=F
hydra/launcher=vectorized``, in ``ROOT/EXP/CONDITION``; a condition shared by two screens (e.g.
the tutorial's initialisation, alone and in the init screen) is trained once, and the defaults
(``baseline``) once per map. A sweep whose N jobs all have a ``summary.json`` of F frames is not
trained again. Every sweep's command, exit status, wall time and the code's git commit go to
``ROOT/commands.json``; the tables say which commits made them (one engine version for a whole table).

Per screen and map, one row per condition: greedy path reached / min-energy optimal (k of n seeds,
two-sided Fisher exact p against the baseline), behaviour success (the last 100 training episodes,
as ``experiments/protocol/readings.py`` reads it), first success (k of n, median frames; two-sided
Mann-Whitney p against the baseline over all seeds, a seed without one counted at the budget, so
later than any success: a censored value that ranks last), all via ``analysis/stats.py``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
for p in (str(ROOT), str(ROOT / "experiments"), str(ROOT / "experiments" / "protocol")):
    if p not in sys.path:
        sys.path.insert(0, p)

from provenance import git_commit  # noqa: E402
from readings import behaviour  # noqa: E402

from analysis.stats import fisher_exact_p, mann_whitney_p  # noqa: E402

# fields of TorchRL's RMSprop node that conf/ leaves at torch's defaults (alpha 0.99, eps 1e-8): added with +
TUTORIAL_RMSPROP = ["+agent.torchrl.optimizer.rmsprop.alpha=0.9", "+agent.torchrl.optimizer.rmsprop.eps=1e-10"]
TUTORIAL_PER = ["replay.priority_clip=1.0", "replay.eps=0.01", "replay.beta_increment=0.001",
                "replay.new_priority=tree", "replay.sampling=segments"]
# Table 1: rolling and hopping cost a reward in (0, -0.1]; defaults roll -0.05, hop -0.1 (conf/config.yaml)
MOVE_REWARDS = (-0.01, -0.05, -0.1)
DEFAULT_ROLL_HOP = (-0.05, -0.1)
# The random memory pre-fill (§4.1.2): uniform-random moves stored before frame 0 (the engine's
# _GroupRun.prefill); check_keys refuses, in one line, an engine without the key.
PREFILL_KEY = "agent.prefill_frames"

# screen -> condition -> overrides (each condition against today's defaults, `baseline`)
SCREENS: dict[str, dict[str, list[str]]] = {
    "tutorial": {"tutorial": ["+preset=tutorial"]},
    "tutorial_each": {  # experiments/screens/tutorial.md, one choice at a time
        "learn_every5": ["agent.learn_every=5"],
        "weight_init_tutorial": ["agent.weight_init=tutorial"],
        "no_terminal_mask": ["agent.terminal_mask=false"],
        "rmsprop_tf1_exact": ["agent.optimizer=rmsprop_tf1"],
        "per_tutorial": TUTORIAL_PER,
        "per_clip1": ["replay.priority_clip=1.0"],
        "per_eps0.01": ["replay.eps=0.01"],
        "per_beta_increment": ["replay.beta_increment=0.001"],
        "per_new_priority_tree": ["replay.new_priority=tree"],
        "per_segments": ["replay.sampling=segments"],
        "observation_relative": ["env.observation=relative"],
    },
    "init": {"weight_init_tutorial": ["agent.weight_init=tutorial"]},  # PyTorch's default (baseline) vs the tutorial's
    "rmsprop": {  # torch's alpha 0.99, eps 1e-8 (baseline) vs TF1's decay 0.9, epsilon 1e-10
        "rmsprop_tf1_exact": ["agent.optimizer=rmsprop_tf1"],  # TF1's own update (ms from 1, eps in the root)
        "rmsprop_tf1": TUTORIAL_RMSPROP,  # torch's update with TF1's two defaults
        "rmsprop_alpha0.9": TUTORIAL_RMSPROP[:1],
        "rmsprop_eps1e-10": TUTORIAL_RMSPROP[1:],
    },
    "move_rewards": {f"roll{r}_hop{h}": [f"env.reward.roll={r}", f"env.reward.hop={h}"]
                     for r in MOVE_REWARDS for h in MOVE_REWARDS if (r, h) != DEFAULT_ROLL_HOP},
    "goal_reward": {f"goal{g}": [f"env.reward.goal={g}"] for g in (1, 5, 20, 100)},  # default 10
    "gamma": {"gamma0.95": ["agent.gamma=0.95"], "gamma0.99": ["agent.gamma=0.99"]},  # default 0.9
    "prefill": {"prefill200000": [f"{PREFILL_KEY}=200000"]},  # §4.1.2: "up to 200 000 states ... initially"
}
SCREEN_TITLES = {
    "tutorial": "The tutorial reading, whole, as `+preset=tutorial`",
    "tutorial_each": "The tutorial reading, one choice at a time",
    "init": "Initialisation: PyTorch's default (baseline) against the tutorial's N(0, 0.3) / 0.1",
    "rmsprop": "RMSProp: torch's α 0.99, eps 1e-8 (baseline) against TF1's decay 0.9, epsilon 1e-10 "
               "(`rmsprop_tf1_exact`: TF1's own update, agent.optimizer=rmsprop_tf1)",
    "move_rewards": "Move rewards across Table 1's range (roll, hop in (0, -0.1]; baseline -0.05, -0.1)",
    "goal_reward": "Goal reward scale (baseline +10)",
    "gamma": "Discount γ (baseline 0.9), from the full start",
    "prefill": "Random memory pre-fill before learning (§4.1.2) against learning_starts = 200",
}
EXPS = ("discrete", "terrainB")
SPLIT = 0.5  # behaviour success at or above it: a seed whose ε-greedy episodes mostly reach the goal
BASELINE = "baseline"


def conditions(screens: list[str]) -> dict[str, list[str]]:
    """The conditions the screens need, baseline first; a name shared by two screens must mean the
    same overrides."""
    out: dict[str, list[str]] = {BASELINE: []}
    for screen in screens:
        for name, overrides in SCREENS[screen].items():
            if out.setdefault(name, overrides) != overrides:
                raise SystemExit(f"error: condition {name!r} has two meanings in SCREENS")
    return out


def check_keys(screens: list[str]) -> None:
    """Refuse, in one line, a screen whose key the config does not have yet (the pre-fill slot)."""
    if "prefill" not in screens:
        return
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from hopper_rl.config import CONFIG_DIR

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="config")
    if OmegaConf.select(cfg, PREFILL_KEY, default=None) is None:
        raise SystemExit(f"error: screen 'prefill' needs {PREFILL_KEY} (a random memory pre-fill before learning), "
                         "which this engine does not have yet; add the key to the engine, then run it")


def command(exp: str, overrides: list[str], seeds: int, frames: int, sweep_dir: Path) -> list[str]:
    return ["nice", "-n", "10", sys.executable, "-m", "hopper_rl.run", "-m", f"+exp={exp}", f"seed=range({seeds})",
            *overrides, f"collector.total_frames={frames}", "hydra/launcher=vectorized", "record.mode=off",
            "progress=false", f"hydra.sweep.dir={sweep_dir}"]


def summaries(sweep_dir: Path) -> list[tuple[Path, dict]]:
    return [(p.parent, json.loads(p.read_text())) for p in sorted(sweep_dir.glob("*/summary.json"))]


def complete(sweep_dir: Path, seeds: int, frames: int) -> bool:
    runs = summaries(sweep_dir) if sweep_dir.is_dir() else []
    return sorted(int(s["seed"]) for _, s in runs) == list(range(seeds)) and all(s["frames"] == frames for _, s in runs)


def train(args: argparse.Namespace, wanted: dict[str, list[str]]) -> None:
    log_path = args.root / "commands.json"
    log = json.loads(log_path.read_text()) if log_path.exists() else []
    for exp in args.exps:
        for name, overrides in wanted.items():
            sweep_dir = args.root / exp / name
            if complete(sweep_dir, args.seeds, args.frames):
                print(f"{exp}/{name}: done ({sweep_dir})", flush=True)
                continue
            cmd = command(exp, overrides, args.seeds, args.frames, sweep_dir)
            shown = shlex.join(cmd[3:]).replace(sys.executable, "python")
            print(f"{exp}/{name}: {shown}", flush=True)
            commit, t0 = git_commit(), time.time()  # the code as the sweep starts: it is what trains
            rc = subprocess.run(cmd, cwd=ROOT).returncode
            log.append({"exp": exp, "condition": name, "command": shown, "rc": rc, "commit": commit,
                        "wall_seconds": round(time.time() - t0, 1), "sweep_dir": str(sweep_dir),
                        "finished_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())})
            args.root.mkdir(parents=True, exist_ok=True)
            log_path.write_text(json.dumps(log, indent=2) + "\n")
            if rc != 0:
                raise SystemExit(f"error: {exp}/{name} exited {rc}: {shown}")


def scores(runs: list[tuple[Path, dict]], frames: int) -> dict:
    """One condition's numbers over its seeds."""
    s = [x for _, x in runs]
    first = [x["first_success"]["frames"] for x in s if x["first_success"]]
    beh = [b for b, _ in (behaviour(d) for d, _ in runs) if b is not None]
    return {
        "n": len(s), "reached": sum(bool(x["greedy"]["reached"]) for x in s),
        "optimal": sum(bool(x["optimal"]) for x in s),
        "behaviour": beh, "first": first,
        # a seed without a success is censored at the budget: later than any success, ranked last
        "first_censored": [x["first_success"]["frames"] if x["first_success"] else frames + 1 for x in s],
    }


def _p(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f}"


def _behaviour(values: list[float]) -> str:
    if not values:
        return "—"
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    # the split first: on discrete the seeds fall in two bands, which a mean ± sd hides (issue 22 §5)
    high = sum(v >= SPLIT for v in values)
    return (f"{high} of {len(values)} ≥ {SPLIT}; {statistics.fmean(values):.2f} ± {sd:.2f} "
            f"({min(values):.2f}-{max(values):.2f})")


def table(screen: str, exp: str, args: argparse.Namespace) -> list[str]:
    rows = []
    base_runs = summaries(args.root / exp / BASELINE)
    if not base_runs:
        return [f"_{exp}: no baseline runs in {args.root / exp / BASELINE}._", ""]
    base = scores(base_runs, args.frames)
    lines = ["| condition | overrides | seeds | greedy reached | p | min-energy optimal | p | "
             "behaviour success, last 100 (seeds ≥ 0.5; mean ± sd, min-max) | first success | median frames to it "
             "| p |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in [BASELINE, *SCREENS[screen]]:
        runs = summaries(args.root / exp / name)
        if not runs:
            rows.append(f"| {name} | not run | | | | | | | | | |")
            continue
        c = scores(runs, args.frames)
        vs = name != BASELINE
        p_reached = fisher_exact_p(c["reached"], c["n"], base["reached"], base["n"]) if vs else None
        p_optimal = fisher_exact_p(c["optimal"], c["n"], base["optimal"], base["n"]) if vs else None
        p_first = mann_whitney_p(c["first_censored"], base["first_censored"]) if vs else None
        median = f"{statistics.median(c['first']):,.0f}" if c["first"] else "—"
        shown = " ".join(f"`{o}`" for o in ([] if name == BASELINE else SCREENS[screen][name])) or "today's defaults"
        rows.append(f"| {name} | {shown} | {c['n']} | {c['reached']}/{c['n']} | {_p(p_reached)} | "
                    f"{c['optimal']}/{c['n']} | {_p(p_optimal)} | {_behaviour(c['behaviour'])} | "
                    f"{len(c['first'])}/{c['n']} | {median} | {_p(p_first)} |")
    return lines + rows + [""]


def report(args: argparse.Namespace, screens: list[str]) -> str:
    log_path = args.root / "commands.json"
    log = json.loads(log_path.read_text()) if log_path.exists() else []
    shown_conditions = conditions(screens)
    commits = sorted({e["commit"] for e in log
                      if e["exp"] in args.exps and e["condition"] in shown_conditions and e["rc"] == 0})
    root = args.root.resolve()
    root_shown = root.relative_to(ROOT) if root.is_relative_to(ROOT) else args.root  # the repo's own paths as such
    shown_args = (f"--screens {','.join(screens)} --exps {','.join(args.exps)} --seeds {args.seeds} "
                  f"--frames {args.frames} --root {root_shown}")
    lines = ["# Issue 22 §2: the readings never screened", ""]
    if args.note:
        lines += [f"**{args.note}**", ""]
    lines += [
        f"Made by `python experiments/screens/run.py {shown_args}` (training what was missing, then these tables; "
        f"each sweep's command is in `{root_shown}/commands.json`). The paper's agent (`+exp=EXP`: Double + Dueling + "
        f"PER, Table 2), {args.seeds} seeds × {args.frames:,} frames per condition, the vectorised engine. Each "
        "condition changes one reading from today's defaults (`baseline`); what the tutorial's choices are and where "
        "its code makes them: [tutorial.md](tutorial.md).",
        "",
        "Columns: the final greedy path (ε = 0) reaches the goal / is min-energy optimal (k of n seeds; p: two-sided "
        "Fisher exact test against the baseline's counts); behaviour success: the success rate of the last 100 "
        "training episodes (ε-greedy, `experiments/protocol/readings.py`); first success: seeds with a successful "
        "training episode, the median frame of it over those seeds, and a two-sided Mann-Whitney p against the "
        "baseline over all seeds with a seed without success counted at the budget (censored: ranked last). "
        "Tests from `analysis/stats.py`. Move and goal rewards change `env.reward`, so the energy a path is scored "
        "by is that condition's own.",
        "",
        "Engine version (git commit of the code that trained these runs): "
        + (", ".join(f"`{c}`" for c in commits) if commits else "not recorded")
        + (" — **more than one: these tables mix engine versions**" if len(commits) > 1 else ""),
        "",
    ]
    for screen in screens:
        lines += [f"## {SCREEN_TITLES[screen]}: `{screen}`", ""]
        for exp in args.exps:
            lines += [f"### {exp}", "", *table(screen, exp, args)]
    text = "\n".join(lines)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    return text


def parse(argv: list[str] | None) -> tuple[argparse.Namespace, list[str]]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--screens", default=",".join(s for s in SCREENS if s != "prefill"),
                    help=f"comma-separated, of {', '.join(SCREENS)}")
    ap.add_argument("--exps", default=",".join(EXPS))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--frames", type=int, default=200_000)
    ap.add_argument("--root", type=Path, default=ROOT / "multirun" / "screens")
    ap.add_argument("--out", type=Path, default=HERE / "README.md")
    ap.add_argument("--note", default="", help="a line at the top of the tables (e.g. that they are a smoke run)")
    ap.add_argument("--report-only", action="store_true", help="write the tables from the runs there; train nothing")
    args = ap.parse_args(argv)
    screens = [s for s in args.screens.split(",") if s]
    bad = [s for s in screens if s not in SCREENS]
    if bad or not screens:
        raise SystemExit(f"error: unknown screen {', '.join(bad) or '(none given)'}; one of {', '.join(SCREENS)}")
    args.exps = [e for e in args.exps.split(",") if e]
    if not args.exps or any(not (ROOT / "conf" / "exp" / f"{e}.yaml").is_file() for e in args.exps):
        raise SystemExit(f"error: --exps must name experiments in conf/exp/, got {args.exps}")
    if args.seeds < 1 or args.frames < 1:
        raise SystemExit(f"error: --seeds and --frames must be >= 1, got {args.seeds}, {args.frames}")
    return args, screens


def main(argv: list[str] | None = None) -> int:
    args, screens = parse(argv)
    wanted = conditions(screens)
    if not args.report_only:
        check_keys(screens)
        train(args, wanted)
    print(report(args, screens))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
