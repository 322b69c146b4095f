"""Learned Q against the oracle's Q* over DQN training (issue 22 §1, the mechanism).

The paper's agent (``+exp=terrainB``, ``+exp=discrete``: Double + dueling + PER, γ = 0.9) trains
for several seeds in the repo's one engine, all jobs as one vectorised group (``train_group``, as
``hydra/launcher=vectorized`` runs them). Its network is kept every ``--every`` frames (the
snapshot mechanism: :func:`capturing_checkpoints`). For each snapshot the learned Q on every cell
(the network on each cell's observation, :func:`hopper_rl.train.evaluation.greedy_q_table`) is
compared with the oracle's exact Q* of the same discounted MDP (``representability.py``'s
:func:`make_problem`: the config's rewards, off-map rule and γ) along the discounted-optimal route
and along the min-energy route: per step the Q* gaps, the learned argmax, whether it is Q*-optimal
and the learned error; the first route step whose greedy action is not Q*-optimal, how much worse
that action is under Q*, and the error there; and V's RMSE over all cells.

    python experiments/mechanism/q_trace.py [--maps terrainB discrete] [--seeds 5]
        [--frames 200000] [--every 10000] [--out multirun/q_trace] [--analyse-only]

Writes (``--out``, not in git) each job's run directory, ``snapshots.pt`` (the networks, a few
hundred kB) and ``q_trace.rrd`` (the Rerun recording: learned V beside V* on the level map, on a
``frame`` timeline); and (in git) ``q_trace.md``, ``results/q_trace.json`` and
``results/q_trace.png``. ``--analyse-only`` redoes the comparison from ``snapshots.pt``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
if str(HERE) not in sys.path:  # representability.py sits beside this script (experiments/ is no package)
    sys.path.insert(0, str(HERE))

from representability import Problem, action_gap, decision_gap, make_problem, route  # noqa: E402

from hopper_rl.agents import make_qnet  # noqa: E402
from hopper_rl.agents.networks import count_height_levels  # noqa: E402
from hopper_rl.config import CONFIG_DIR  # noqa: E402
from hopper_rl.env import make_env, make_rewards  # noqa: E402
from hopper_rl.safe_load import load_data_only  # noqa: E402
from hopper_rl.train import engine  # noqa: E402
from hopper_rl.train.evaluation import greedy_q_table, greedy_rollout  # noqa: E402
from hopper_rl.train.inputs import prepare  # noqa: E402

RESULTS = HERE / "results"
MAPS = ("terrainB", "discrete")
ROUTES = ("discounted", "min_energy")


# -- training, with the network kept every N frames ----------------------------------------------------
def compose_run(exp: str, seed: int, frames: int, every: int, extra: Sequence[str] = ()) -> DictConfig:
    """``+exp=EXP`` as ``python -m hopper_rl.run`` composes it, with this seed and budget, periodic
    checkpoints every ``every`` frames, and no recording or progress bar (both outside what is
    learned: ``hopper_rl.config.NOT_LEARNING_KEYS``)."""
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=[
            f"+exp={exp}", f"seed={seed}", f"collector.total_frames={frames}", f"checkpoint.every_frames={every}",
            "record.mode=off", "progress=false", *extra])


@dataclass(frozen=True)
class Snapshot:
    frames: int
    status: str  # "periodic" (checkpoint.every_frames) or "finished" (the run's end)
    qnet: dict[str, torch.Tensor]  # make_qnet's state_dict


@contextmanager
def capturing_checkpoints(store: dict[Path, list[Snapshot]]) -> Iterator[None]:
    """While active, every checkpoint the engine writes also leaves its ``qnet`` in ``store`` (by
    run directory), so a run with ``checkpoint.every_frames=N`` yields its network every N frames.

    Why this way, the cheapest exact one:

    - Training in chunks (``total_frames=10k``, then ``resume=true`` with 20k, ...) is refused by
      the engine (``collector.total_frames`` changes what is learned: ``config_changes``), and it
      would not be the same run anyway: PER's β is annealed over ``collector.total_frames``
      (``replay.beta_anneal_frames: null``), so a run told it has 20k frames is not the first 20k
      frames of a 200k one.
    - Stopping the run after each periodic checkpoint and resuming it with the same budget would
      be exact (a resume equals the uninterrupted run, bit for bit: tests/test_reliability.py),
      but costs a process start and a replay-memory reload per snapshot.
    - ``evals.csv`` holds each evaluation's greedy path, not the network.
    - So one run, with ``checkpoint.every_frames`` (a setting that does not change what is
      learned), and the engine's own checkpoint writer wrapped here: the file it writes every N
      frames replaces the last one, so its network is copied out as it is written. The weights are
      exactly the engine's at that frame; the engine's greedy evaluation at that frame ran on the
      same weights (it evaluates before it checkpoints, with no update between), which
      :func:`check_against_evals` verifies path for path. The engine's code is untouched: the
      wrapper calls the original and only reads what it was given."""
    original = engine.atomic_save

    def save(obj: Any, path: Path) -> None:
        original(obj, path)
        if isinstance(obj, dict) and obj.get("status") in ("periodic", "finished"):
            store.setdefault(Path(path).parent, []).append(
                Snapshot(int(obj["frames"]), str(obj["status"]), {k: v.clone() for k, v in obj["qnet"].items()}))

    engine.atomic_save = save
    try:
        yield
    finally:
        engine.atomic_save = original


def train_with_snapshots(cfgs: Sequence[DictConfig], run_dirs: Sequence[Path]) -> list[list[Snapshot]]:
    """Train the jobs as one group (fresh: their run directories are emptied first) and return each
    job's snapshots in frame order."""
    jobs = []
    for cfg, run_dir in zip(cfgs, run_dirs, strict=True):
        if run_dir.exists():
            shutil.rmtree(run_dir)
        run_dir.mkdir(parents=True)
        jobs.append(engine.Job(cfg, run_dir, run_dir.name, prepare(cfg)))
    store: dict[Path, list[Snapshot]] = {}
    torch.set_num_threads(int(cfgs[0].threads))
    with capturing_checkpoints(store):
        engine.train_group(jobs)
    return [sorted(store.get(Path(d), []), key=lambda s: s.frames) for d in run_dirs]


# -- the learned Q against Q* -----------------------------------------------------------------------
def problem_for(cfg: DictConfig, name: str) -> Problem:
    """The oracle's exact solution of the MDP the run's agent learns (its map, rewards, off-map
    rule and γ), built by ``representability.py``'s :func:`make_problem`."""
    terrain = prepare(cfg).terrain
    env = make_env(cfg.env, terrain, seed=0)
    return make_problem(name, terrain, make_rewards(cfg.env.reward), float(cfg.agent.gamma), str(cfg.env.off_map),
                        env, cfg.agent)


def learned_q(problem: Problem, qnet_state: dict[str, torch.Tensor]) -> np.ndarray:
    """The network's Q on every cell ``(S, 4)``: ``make_qnet`` with the run's agent, loaded with
    ``qnet_state``, on the observation table (as the greedy evaluation does)."""
    obs = problem.env.observations
    net = make_qnet(problem.agent, obs.shape[1], problem.terrain.levels.size,
                    height_levels=count_height_levels(problem.terrain.levels))
    net.load_state_dict(qnet_state)
    return greedy_q_table(net, problem.env).double().numpy()


def route_rows(problem: Problem, q: np.ndarray, path: Sequence[tuple[int, int]]) -> list[dict[str, Any]]:
    """Per step of the cell path ``path`` (start first): the cell, the route's action, Q*'s gaps
    there (``route_gap``: the route action's Q* minus the best other action's; ``decision_gap``:
    V* minus the best non-optimal action's Q*), the learned argmax, whether it is Q*-optimal, how
    much worse it is under Q* (``q_star_gap`` = V*(s) − Q*(s, argmax Q)), the learned errors
    (largest over the 4 actions, and at the learned argmax) and the learned margin (its Q minus
    the learned Q of the best Q*-optimal action: > 0 where it is wrong)."""
    qs, opt = problem.q_star, problem.optimal
    steps = route(problem, list(path))
    rows = []
    for i, (s, a) in enumerate(steps):
        g = int(q[s].argmax())
        rows.append({
            "step": i, "to_goal": len(steps) - i, "cell": list(problem.terrain.cell(s)), "action": int(a),
            "v_star": float(qs[s].max()), "route_gap": action_gap(qs[s], a),
            "decision_gap": decision_gap(qs[s], opt[s]), "greedy": g, "optimal": bool(opt[s, g]),
            "q_star_gap": float(qs[s].max() - qs[s, g]),
            "error_max": float(np.abs(q[s] - qs[s]).max()), "error_greedy": float(abs(q[s, g] - qs[s, g])),
            "learned_margin": float(q[s, g] - q[s][opt[s]].max()),
        })
    return rows


def first_wrong(rows: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """The first route step (from the start) whose learned greedy action is not Q*-optimal, or None."""
    return next((dict(r) for r in rows if not r["optimal"]), None)


def trace(problem: Problem, q: np.ndarray) -> dict[str, Any]:
    """One snapshot's learned Q table ``q`` against Q*: V and Q RMSE over every cell but the goal,
    the greedy rollout from the start, and per route its rows and first wrong step."""
    rows, qs = problem.rows, problem.q_star
    v, v_star = q.max(axis=1), qs.max(axis=1)
    roll = greedy_rollout(torch.as_tensor(q), problem.env, problem.gamma)
    greedy = q.argmax(axis=1)
    out: dict[str, Any] = {
        "v_rmse": float(np.sqrt(((v - v_star)[rows] ** 2).mean())),
        "q_rmse": float(np.sqrt(((q - qs)[rows] ** 2).mean())),
        "v_start": float(v[problem.terrain.index(problem.terrain.start)]),
        "agree_all": float(problem.optimal[rows, greedy[rows]].mean()),
        "reaches_goal": roll.reached, "energy": roll.energy, "greedy_path": [list(c) for c in roll.path],
        "routes": {},
    }
    me = problem.min_energy
    for which, path in (("discounted", problem.discounted.path), ("min_energy", me and me.path)):
        if path is None:
            continue
        r = route_rows(problem, q, path)
        out["routes"][which] = {"rows": r, "first_wrong": first_wrong(r), "wrong": sum(not x["optimal"] for x in r),
                                "steps": len(r)}
    return out


def evals_paths(run_dir: Path) -> dict[int, list[list[int]]]:
    """The greedy path the engine logged at each evaluation (``evals.csv``), by frame."""
    with (run_dir / engine.EVALS_CSV).open() as f:
        return {int(row["frames"]): json.loads(row["path"]) for row in csv.DictReader(f)}


def check_against_evals(traces: Sequence[dict[str, Any]], frames: Sequence[int], run_dir: Path) -> int:
    """How many snapshots' greedy rollouts differ from the path the engine's own evaluation logged
    at the same frame (0: the snapshots are the networks the engine evaluated)."""
    logged = evals_paths(run_dir)
    return sum(logged.get(f) != t["greedy_path"] for t, f in zip(traces, frames, strict=True))


# -- outputs -----------------------------------------------------------------------------------------------
def _g(x: float | None) -> str:
    return "—" if x is None else (f"{x:.2e}" if abs(x) < 1e-2 and x != 0 else f"{x:.3g}")


def _median(xs: Sequence[float]) -> float | None:
    return float(np.median(xs)) if len(xs) else None


def summary_rows(result: dict[str, Any], which: str) -> list[dict[str, Any]]:
    """Across seeds, per snapshot frame: seeds with a wrong step on the route, the first wrong
    step's index (median, min), its Q* gap and learned error (medians), V RMSE (median, range),
    greedy paths reaching the goal."""
    seeds = result["seeds"]
    out = []
    for i, f in enumerate(result["frames"]):
        ts = [s["traces"][i] for s in seeds]
        fws = [t["routes"][which]["first_wrong"] for t in ts if which in t["routes"]]
        wrong = [fw for fw in fws if fw is not None]
        rm = [t["v_rmse"] for t in ts]
        out.append({
            "frames": f, "seeds": len(ts), "with_wrong": len(wrong),
            "step_median": _median([w["step"] for w in wrong]),
            "step_min": min((w["step"] for w in wrong), default=None),
            "gap_median": _median([w["q_star_gap"] for w in wrong]),
            "error_median": _median([w["error_max"] for w in wrong]),
            "v_rmse_median": float(np.median(rm)), "v_rmse_min": min(rm), "v_rmse_max": max(rm),
            "reached": sum(t["reaches_goal"] for t in ts),
        })
    return out


def markdown(results: Sequence[dict[str, Any]], meta: dict[str, Any]) -> str:
    lines = ["# Learned Q against Q* over training (generated by `q_trace.py`)", "",
             f"Command: `{meta['command']}`; {meta['wall_s']:.0f} s wall"
             + (" (the comparison only, from the networks in an earlier run's `snapshots.pt`)" if meta["analyse_only"]
                else " (training and comparison)")
             + f". Seeds {meta['seeds']}, "
             f"{meta['frames']} frames, a snapshot every {meta['every']} frames (the engine's own evaluation "
             f"at the same frames logged the same greedy paths: {meta['eval_mismatches']} mismatches).", "",
             "Step: route steps from the start (0 = the start cell) to the first cell whose learned greedy "
             "action is not Q*-optimal. Q* gap: V*(s) − Q*(s, learned argmax) there. Error: the largest "
             "|Q − Q*| over the 4 actions there. Decision gap: V*(s) − the best non-optimal action's Q*.", ""]
    for r in results:
        for which in ROUTES:
            if which not in r["oracle"]:
                continue
            o = r["oracle"][which]
            lines += [f"## {r['map']}, {which.replace('_', '-')} route ({o['steps']} steps; decision gap at "
                      f"the start {_g(o['decision_gaps'][0])}, below 1e-3 on {o['below_1e-3']} of its cells)", "",
                      "| frames | seeds wrong on route | first wrong step (median, min) | Q* gap there (median) | "
                      "error there (median) | V RMSE (median, range) | greedy reaches goal |",
                      "|---|---|---|---|---|---|---|"]
            for row in summary_rows(r, which):
                step = "—" if row["step_median"] is None else f"{row['step_median']:g} ({row['step_min']})"
                lines.append(f"| {row['frames']} | {row['with_wrong']}/{row['seeds']} | {step} | "
                             f"{_g(row['gap_median'])} | {_g(row['error_median'])} | {row['v_rmse_median']:.3f} "
                             f"({row['v_rmse_min']:.3f}–{row['v_rmse_max']:.3f}) | {row['reached']}/{row['seeds']} |")
            lines.append("")
        lines += [f"### {r['map']}: the last snapshot, per seed", "",
                  "| seed | route | first wrong step (to goal) | cell | decision gap | Q* gap | error there | "
                  "learned margin | wrong cells on route | V RMSE |", "|---|---|---|---|---|---|---|---|---|---|"]
        for s in r["seeds"]:
            t = s["traces"][-1]
            for which in ROUTES:
                if which not in t["routes"]:
                    continue
                rt = t["routes"][which]
                fw = rt["first_wrong"]
                if fw is None:
                    lines.append(f"| {s['seed']} | {which} | — | — | — | — | — | — | 0/{rt['steps']} | "
                                 f"{t['v_rmse']:.3f} |")
                else:
                    lines.append(f"| {s['seed']} | {which} | {fw['step']} ({fw['to_goal']}) | {fw['cell']} | "
                                 f"{_g(fw['decision_gap'])} | {_g(fw['q_star_gap'])} | {_g(fw['error_max'])} | "
                                 f"{_g(fw['learned_margin'])} | {rt['wrong']}/{rt['steps']} | {t['v_rmse']:.3f} |")
        lines.append("")
    return "\n".join(lines)


def figure(results: Sequence[dict[str, Any]], path: Path) -> None:
    """Per map: the first wrong step over training (each seed), V RMSE (each seed), and at the last
    snapshot the learned error against Q*'s decision gap along the discounted-optimal route."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(len(results), 3, figsize=(15, 3.8 * len(results)), squeeze=False)
    for row, r in zip(axes, results, strict=True):
        frames = np.array(r["frames"])
        for i, s in enumerate(r["seeds"]):
            colour = plt.cm.tab10(i % 10)
            for which, style in (("discounted", "o-"), ("min_energy", "s:")):
                fws = [t["routes"][which]["first_wrong"] for t in s["traces"]]
                steps = [np.nan if fw is None else fw["step"] for fw in fws]
                row[0].plot(frames, steps, style, ms=3, lw=1, alpha=0.7, color=colour,
                            label=f"seed {s['seed']}" if which == "discounted" else None)
            row[1].semilogy(frames, [t["v_rmse"] for t in s["traces"]], "-", lw=1, color=colour,
                            label=f"seed {s['seed']}")
        row[0].set_title(f"{r['map']}: first wrong route step (o: disc.-optimal, s: min-energy)", fontsize=9)
        row[0].set_xlabel("frames")
        row[0].set_ylabel("steps from start")
        row[0].legend(fontsize=6)
        row[1].set_title(f"{r['map']}: RMSE of V = max_a Q against V* (all cells)", fontsize=9)
        row[1].set_xlabel("frames")
        o = r["oracle"]["discounted"]
        x = np.arange(o["steps"])
        row[2].semilogy(x, [max(g or 1e-6, 1e-6) for g in o["decision_gaps"]], "k-", lw=1.5,
                        label="Q* decision gap")
        for i, s in enumerate(r["seeds"]):
            rows = s["traces"][-1]["routes"]["discounted"]["rows"]
            colour = plt.cm.tab10(i % 10)
            row[2].semilogy(x, [q["error_max"] for q in rows], "-", lw=0.8, alpha=0.7, color=colour)
            bad = [q["step"] for q in rows if not q["optimal"]]
            row[2].semilogy(bad, [max(rows[j]["q_star_gap"], 1e-6) for j in bad], "x", color=colour, ms=5)
        row[2].set_title(f"{r['map']}, frame {frames[-1]}: lines max |Q−Q*| per route cell,\n"
                         "x: a wrong greedy action, at its Q* gap", fontsize=9)
        row[2].set_xlabel("discounted-optimal route step from start")
        row[2].legend(fontsize=7)
        for ax in row[:2]:
            ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1000:g}k"))
        for ax in row:
            ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _symlog_colours(v: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """RGB of values on a symmetric log scale (linear below 1e-3, where B's start gaps live), the
    scale shared by the learned and the exact value maps so the two images compare by colour."""
    import matplotlib

    def f(x: np.ndarray | float) -> np.ndarray:
        return np.sign(x) * np.log10(1 + np.abs(x) / 1e-3)

    t = np.clip((f(v) - f(lo)) / max(f(hi) - f(lo), 1e-12), 0, 1)
    return (matplotlib.colormaps["viridis"](t)[..., :3] * 255).astype(np.uint8)


def record(results: Sequence[dict[str, Any]], problems: dict[str, Problem], path: Path) -> None:
    """The Rerun recording: per map and seed, the learned V(s) = max_a Q(s, a) beside V*(s), each as
    a colour image over the level map (``{map}/seed{k}/learned``, ``{map}/oracle``) and as exact
    numbers (``…/values``: a tensor), on the ``frame`` timeline, one row per snapshot; the two
    routes (static), the learned greedy path and the first wrong cell on each route per snapshot,
    and V RMSE and the first wrong step as scalars."""
    import rerun as rr
    import rerun.blueprint as rrb

    from hopper_rl.record import colours as pal
    from hopper_rl.record.geometry import cell_centres

    views = []
    for r in results:
        views.append(rrb.Spatial2DView(origin=f"{r['map']}/oracle", name=f"{r['map']}: V* (oracle)"))
        views += [rrb.Spatial2DView(origin=f"{r['map']}/seed{s['seed']}/learned",
                                    name=f"{r['map']} seed {s['seed']}: learned V") for s in r["seeds"]]
    blueprint = rrb.Blueprint(rrb.Grid(*views), rrb.TimePanel(timeline="frame"), collapse_panels=True)
    rec = rr.RecordingStream("hopper_rl_q_trace", recording_id="q_trace")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    rec.save(tmp, default_blueprint=blueprint)
    for r in results:
        p = problems[r["map"]]
        t, shape = p.terrain, p.terrain.levels.shape
        v_star = p.q_star.max(axis=1)
        goal = t.index(t.goal)
        finite = np.delete(v_star, goal)
        lo, hi = float(finite.min()), float(finite.max())
        roots = [f"{r['map']}/oracle"] + [f"{r['map']}/seed{s['seed']}/learned" for s in r["seeds"]]
        for root in roots:
            rec.log(f"{root}/levels", rr.Image(pal.level_colours(t.levels), draw_order=0.0), static=True)
            for which, colour in (("discounted", (255, 255, 255)), ("min_energy", (230, 0, 180))):
                route_path = p.discounted.path if which == "discounted" else p.min_energy and p.min_energy.path
                if route_path:
                    rec.log(f"{root}/route/{which}", rr.LineStrips2D([cell_centres(route_path)], radii=0.15,
                                                                     colors=[colour], draw_order=2.0), static=True)
            rec.log(f"{root}/start", rr.Points2D(cell_centres([t.start]), radii=0.45, colors=[pal.START_COLOUR],
                                                 draw_order=3.0), static=True)
        rec.log(f"{r['map']}/oracle/value", rr.Image(_symlog_colours(v_star.reshape(shape), lo, hi), opacity=0.8,
                                                     draw_order=1.0), static=True)
        rec.log(f"{r['map']}/oracle/values", rr.Tensor(v_star.reshape(shape).astype(np.float32)), static=True)
        for s in r["seeds"]:
            root = f"{r['map']}/seed{s['seed']}"
            for f, tr, v in zip(r["frames"], s["traces"], s["v"], strict=True):
                rec.set_time("frame", sequence=int(f))
                img = np.asarray(v, dtype=np.float64).reshape(shape)
                rec.log(f"{root}/learned/value", rr.Image(_symlog_colours(img, lo, hi), opacity=0.8, draw_order=1.0))
                rec.log(f"{root}/learned/values", rr.Tensor(img.astype(np.float32)))
                colour = pal.GREEDY_REACHED_COLOUR if tr["reaches_goal"] else pal.GREEDY_FAILED_COLOUR
                rec.log(f"{root}/learned/greedy", rr.LineStrips2D([cell_centres(tr["greedy_path"])], radii=0.1,
                                                                  colors=[colour], draw_order=4.0))
                for which in ROUTES:
                    fw = tr["routes"].get(which, {}).get("first_wrong")
                    ent = f"{root}/learned/first_wrong/{which}"
                    if fw is None:
                        rec.log(ent, rr.Clear(recursive=False))
                    else:
                        rec.log(ent, rr.Points2D(cell_centres([fw["cell"]]), radii=0.5, colors=[(255, 0, 0)],
                                                 labels=[f"step {fw['step']}: Q* gap {fw['q_star_gap']:.2g}"],
                                                 draw_order=5.0))
                    step = math.nan if fw is None else float(fw["step"])
                    rec.log(f"{root}/metrics/first_wrong_step/{which}", rr.Scalars(step))
                rec.log(f"{root}/metrics/v_rmse", rr.Scalars(tr["v_rmse"]))
    rec.flush()
    rec.disconnect()
    tmp.replace(path)


# -- the run -------------------------------------------------------------------------------------------------
def oracle_summary(problem: Problem) -> dict[str, Any]:
    """Q*'s own numbers along each route: its decision gaps step by step."""
    out = {}
    for which, path in (("discounted", problem.discounted.path),
                        ("min_energy", problem.min_energy and problem.min_energy.path)):
        if path is None:
            continue
        steps = route(problem, list(path))
        gaps = [decision_gap(problem.q_star[s], problem.optimal[s]) for s, _ in steps]
        out[which] = {"steps": len(steps), "decision_gaps": gaps,
                      "below_1e-3": sum(g is not None and g < 1e-3 for g in gaps),
                      "v_star_start": float(problem.q_star[steps[0][0]].max())}
    return out


def analyse(name: str, cfg: DictConfig, snapshots: dict[int, list[Snapshot]], run_dirs: dict[int, Path] | None
            ) -> tuple[dict[str, Any], Problem, int]:
    """Every seed's snapshots traced against Q*; the count of snapshots whose greedy path differs from
    the one logged in ``evals.csv`` at that frame (when the run directories are given)."""
    problem = problem_for(cfg, name)
    frames = [s.frames for s in next(iter(snapshots.values()))]
    seeds, mismatches = [], 0
    for seed, snaps in sorted(snapshots.items()):
        if [s.frames for s in snaps] != frames:
            raise RuntimeError(f"{name} seed {seed}: snapshots at {[s.frames for s in snaps]}, expected {frames}")
        qs = [learned_q(problem, s.qnet) for s in snaps]
        traces = [trace(problem, q) for q in qs]
        if run_dirs is not None:
            mismatches += check_against_evals(traces, frames, run_dirs[seed])
        seeds.append({"seed": seed, "traces": traces, "v": [q.max(axis=1).tolist() for q in qs]})
    result = {"map": name, "gamma": problem.gamma, "frames": frames, "oracle": oracle_summary(problem), "seeds": seeds}
    return result, problem, mismatches


def _slim(t: dict[str, Any]) -> dict[str, Any]:
    """A trace without its per-step route rows (kept: each route's first wrong step and counts)."""
    return {**t, "routes": {w: {k: v for k, v in rt.items() if k != "rows"} for w, rt in t["routes"].items()}}


def save_snapshots(path: Path, snapshots: dict[int, list[Snapshot]]) -> None:
    torch.save({str(k): [{"frames": s.frames, "status": s.status, "qnet": s.qnet} for s in v]
                for k, v in snapshots.items()}, path)


def load_snapshots(path: Path) -> dict[int, list[Snapshot]]:
    data = load_data_only(path)  # data only (weights_only): tensors and plain containers
    return {int(k): [Snapshot(int(s["frames"]), str(s["status"]), s["qnet"]) for s in v] for k, v in data.items()}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", nargs="+", default=list(MAPS), help="+exp= names")
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1")
    ap.add_argument("--frames", type=int, default=200_000)
    ap.add_argument("--every", type=int, default=10_000, help="a snapshot every this many frames")
    ap.add_argument("--out", type=Path, default=ROOT / "multirun" / "q_trace", help="runs, snapshots, recording")
    ap.add_argument("--results", type=Path, default=RESULTS)
    ap.add_argument("--md", type=Path, default=HERE / "q_trace.md")
    ap.add_argument("--analyse-only", action="store_true", help="reuse --out's snapshots.pt")
    ap.add_argument("--command", default=None, help="the command line to print in the report")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    cfgs = {(m, s): compose_run(m, s, args.frames, args.every) for m in args.maps for s in range(args.seeds)}
    run_dirs = {key: args.out / key[0] / f"seed{key[1]}" for key in cfgs}
    snap_file = args.out / "snapshots.pt"
    if args.analyse_only:
        loaded = load_snapshots(snap_file)
        snaps = {key: loaded[i] for i, key in enumerate(cfgs)}
    else:
        # every map and seed in one vectorised group: the vertices observation's size does not
        # depend on the map, so the engine trains them together (group_key) -- one process, one loop
        got = train_with_snapshots(list(cfgs.values()), list(run_dirs.values()))
        snaps = dict(zip(cfgs, got, strict=True))
        args.out.mkdir(parents=True, exist_ok=True)
        save_snapshots(snap_file, {i: s for i, s in enumerate(snaps.values())})
    results, problems, mismatches = [], {}, 0
    for m in args.maps:
        keys = [k for k in cfgs if k[0] == m]
        r, p, bad = analyse(m, cfgs[keys[0]], {k[1]: snaps[k] for k in keys}, {k[1]: run_dirs[k] for k in keys})
        results.append(r)
        problems[m] = p
        mismatches += bad
    wall = time.perf_counter() - t0
    command = args.command or " ".join(["python experiments/mechanism/q_trace.py",
                                        *(sys.argv[1:] if argv is None else argv)])
    meta = {"command": command, "wall_s": wall, "seeds": args.seeds, "frames": args.frames, "every": args.every,
            "maps": args.maps, "eval_mismatches": mismatches, "analyse_only": args.analyse_only,
            "torch": torch.__version__}
    record(results, problems, args.out / "q_trace.rrd")
    args.results.mkdir(parents=True, exist_ok=True)
    figure(results, args.results / "q_trace.png")
    # per-step rows for the last snapshot only: all of them would make the file several MB
    slim = [{**r, "seeds": [{"seed": s["seed"], "traces": [_slim(t) for t in s["traces"][:-1]] + s["traces"][-1:]}
                            for s in r["seeds"]]} for r in results]
    (args.results / "q_trace.json").write_text(json.dumps({"meta": meta, "maps": slim}, indent=None))
    args.md.write_text(markdown(results, meta))
    print(f"wrote {args.md}, {args.results / 'q_trace.json'}, {args.results / 'q_trace.png'}, "
          f"{args.out / 'q_trace.rrd'}: {wall:.0f} s, {mismatches} snapshot/evaluation mismatches")


if __name__ == "__main__":
    main()
