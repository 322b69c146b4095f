"""Rebuild ``experiments/<name>/`` from sweep directories: results (via ``analysis``) and README.

    python experiments/build.py SWEEP_DIR [SWEEP_DIR ...] [--staging DIR]

Every finished job (``summary.json``) of the given sweeps is filed under its ``+exp=NAME``
(recordings left behind; checkpoints kept, since a run written before summaries carried both gaps
has them recomputed from its network), each experiment is analysed into
``experiments/NAME/results/`` (``python -m analysis``: figures, Table 3) and its README is written
from the measured numbers: Table 3's indicators beside the paper's, both readings of "converged"
(the greedy path; the ε-greedy behaviour of the last training episodes, as
``experiments/protocol/readings.py`` reads it), both gaps to the oracle, one table row per run and
the command of every sweep beside its numbers. Conditions are told apart by their overrides (one
experiment may hold the paper's agent at two budgets, and ``agent=tabular``). The overview table in
``experiments/README.md`` (between its ``build.py`` markers) is rewritten from the same numbers, and
``experiments/verdict.py`` then writes VERDICT.md's numbers from these tables (the ``stats`` extra).
Unfinished jobs are listed and skipped: a README reports what ran to the end.
"""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import shutil
import statistics
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
EXP_DIR = ROOT / "experiments"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(EXP_DIR / "protocol"))  # readings.py: the protocol's two readings, one copy
sys.path.insert(0, str(EXP_DIR))  # verdict.py: VERDICT.md's numbers from the tables this writes

from omegaconf import OmegaConf  # noqa: E402
from readings import LAST, behaviour, fmt, greedy_failure  # noqa: E402

from analysis.load import condition_overrides, slug  # noqa: E402
from analysis.report import paper_figs, report  # noqa: E402
from analysis.table import PAPER_TABLE3, stats  # noqa: E402
from hopper_rl.terrain import make_terrain  # noqa: E402

PAPER_AGENT = ("double_dueling", "prioritized")  # Table 2's agent, what every conf/exp/*.yaml forces
README_BEGIN = "<!-- build.py: results table, begin -->"
README_END = "<!-- build.py: results table, end -->"
SWEEPS_BEGIN = "<!-- build.py: sweeps, begin -->"
SWEEPS_END = "<!-- build.py: sweeps, end -->"

_DISCRETE_PAPER_TEXT = ("a 30 × 30 plateau map, start [2.5, 27.5] → target [26.5, 3.5]; the converged path has "
                        "48 steps mixing walks, rolls and hops (Fig. 10); steps per episode fall and settle "
                        "(Figs. 11-12); accumulated Qtarget rises and settles (Fig. 13).")
EXPERIMENTS: dict[str, dict[str, str]] = {
    "discrete": {"title": "Discrete level map (§4.1, Figs. 9-13)", "paper": _DISCRETE_PAPER_TEXT},
    "discrete_paper": {
        "title": "Discrete level map with the paper's Fig. 9 character (§4.1, Figs. 9-13)",
        "paper": _DISCRETE_PAPER_TEXT + " Fig. 9's map is unpublished; this one (`terrain=discrete_paper`, "
                 "`hopper_rl.terrain.discrete_paper`, seed 55) is generated to have its character: plateaus and "
                 "basins, cliffs beside the route, a min-energy route through the interior (`+exp=discrete` "
                 "keeps the first stand-in map)."},
    "terrainA": {"title": "Continuous terrain A (§4.2, Figs. 14-16, 18 left, 19)",
                 "paper": "surface A converted to levels (§2.1), start [1.5, 1.5] → target [25.5, 27.5]; a "
                          "converged path around the hills (Fig. 16)."},
    "terrainB": {"title": "Continuous terrain B (§4.2, Figs. 14, 15, 17, 18 right, 20)",
                 "paper": "surface B converted to levels, start [4.5, 27.5] → target [23.5, 3.5]; a converged "
                          "path around the central peak (Fig. 17)."},
}
_CHANGE = {True: "the converged path is unchanged from B", False: "the path changes near the perturbed cells"}
for _k in range(1, 5):
    _p = PAPER_TABLE3[_k]
    EXPERIMENTS[f"perturb{_k}pct"] = {
        "title": f"Terrain B with {_k} % of cells perturbed (§4.2.2, Fig. 21, Table 3)",
        "paper": f"{9 * _k} of B's 900 cells changed by ±1 level (☆ in Fig. 21), one run: first success after "
                 f"{_p['frames']:,} frames and {_p['seconds']} s, converged at episode {_p['episode']:,} "
                 f"(Table 3); {_CHANGE[_k <= 2]}."}

FIGURE_TEXT = {  # file suffix -> (caption, the paper's figure kind in analysis.report.PAPER_FIGS)
    "steps": ("Steps per episode: each seed's rolling median thin, the median across seeds of those bold with "
              "their interquartile range shaded, the min-energy path's steps dashed; the paper's reading of its "
              "figure beside ours; below, one panel per seed (raw values as dots, rolling median, first success "
              "dotted)", "steps"),
    "qtarget": ("Accumulated Qtarget per episode, drawn the same way", "qtarget"),
    "paths": ("Final greedy path of every seed (red: does not reach the target) against the oracle's min-energy "
              "path", "paths"),
    "energy_gap": ("The greedy path's energy above the oracle's minimum at each evaluation, and whether it "
                   "reached the target (not in the paper)", None),
    "levels": ("Level map, start and target", "levels"),
    "terrain3d": ("The terrain in 3-D", "terrain3d"),
}


# ---------------------------------------------------------------- labels, commands, formatting

def exp_name(overrides: list[str]) -> str | None:
    for o in overrides:
        if o.startswith("+exp="):
            return o.split("=", 1)[1]
    return None


def condition_label(agent: str, replay: str, overrides: list[str]) -> str:
    """A condition's name in the READMEs: which agent (the paper's, or ``agent=NAME``), then every
    override that changes what is learned besides the experiment and the agent
    (``collector.total_frames=1000000``); seeds and logging switches are not part of it."""
    who = "the paper's agent" if (agent, replay) == PAPER_AGENT else f"agent={agent} ({replay} replay)"
    rest = [o for o in condition_overrides(overrides) if not o.lstrip("+~").startswith(("exp=", "agent=", "replay="))]
    return f"{who}, {' '.join(rest)}" if rest else who


def sweep_command(task: list[str], hydra: list[str], name: str) -> str:
    """The command line that made a sweep, from its ``multirun.yaml`` (task and Hydra overrides), with
    the sweep directory put at ``multirun/NAME`` inside the repository."""
    hy = [f"hydra.sweep.dir=multirun/{name}" if o.startswith("hydra.sweep.dir=") else o
          for o in hydra if o != "hydra.mode=MULTIRUN"]
    return "python -m hopper_rl.run -m " + " ".join(shlex.quote(o) for o in [*task, *hy])


def run_command(overrides: list[str]) -> str:
    """The command line of a single run (a run directory outside any sweep)."""
    return "python -m hopper_rl.run " + " ".join(shlex.quote(o) for o in overrides)


def indicator_cell(st: dict[str, Any], digits: int = 0) -> str:
    """``mean ± sd (reached in k of n seeds)`` over the seeds that reached it, or ``not reached in
    any of n seeds``: a null indicator is counted, never filled in."""
    n, k = st["n"], st["reached"]
    if k == 0:
        return f"not reached in any of {n} seed{'s' if n != 1 else ''}"
    sd = f" ± {st['sd']:,.{digits}f}" if k > 1 else ""
    return f"{st['mean']:,.{digits}f}{sd} (reached in {k} of {n} seed{'s' if n != 1 else ''})"


def mean_sd(values: list[float], digits: int = 0) -> str:
    """readings.py's ``mean ± sd`` (``—`` for none), but one value alone without its ``± 0``."""
    if len(values) == 1:
        return f"{values[0]:,.{digits}f}"
    return fmt(values, digits)


def seeds_text(k: int, n: int) -> str:
    return f"{k} of {n} seed{'s' if n != 1 else ''}"


def counts_text(counts: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) or "—"


FAILURE_PROSE = {"loop": "loop (the greedy path revisits a cell, so it would fly round for ever)",
                 "hazard or cap": "stop short (a hazard, or the step cap)"}


def failures_prose(counts: dict[str, int], total: int) -> str:
    """``all 10 loop (...)`` / ``the other 9 loop (...)`` / ``of the other 5, 3 loop (...) and 2 stop
    short (...)``: how the greedy paths that miss the target end."""
    missed = sum(counts.values())
    kinds = sorted(counts.items())
    if len(kinds) == 1:
        who = f"all {missed}" if missed == total else f"the other {missed}"
        return f"{who} {FAILURE_PROSE.get(kinds[0][0], kinds[0][0])}"
    who = "of all" if missed == total else "of the other"
    return f"{who} {missed}, " + " and ".join(f"{v} {FAILURE_PROSE.get(k, k)}" for k, v in kinds)


# ---------------------------------------------------------------- staging and reading

def stage(sweeps: list[Path], staging: Path) -> tuple[dict[str, Path], dict[str, str], list[str]]:
    """Copy each finished job (without recordings) to staging/<exp>/<sweep>-<job>; returns the
    experiment folders, each staged job's command (by its staged name) and the skipped jobs."""
    names = [s.name for s in sweeps]
    if len(set(names)) != len(names):
        raise SystemExit(f"error: sweep directories need distinct names (staged as NAME-JOB): {names}")
    if staging.exists():
        shutil.rmtree(staging)
    dirs: dict[str, Path] = {}
    commands: dict[str, str] = {}
    skipped = []
    for sweep in sweeps:
        multirun = sweep / "multirun.yaml"
        sweep_cmd = None
        if multirun.is_file():
            ov = OmegaConf.load(multirun).hydra.overrides
            sweep_cmd = sweep_command([str(o) for o in ov.task], [str(o) for o in ov.hydra], sweep.name)
        for cfg in sorted(sweep.rglob(".hydra/overrides.yaml")):
            job = cfg.parent.parent
            overrides = [str(o) for o in OmegaConf.load(cfg)]
            name = exp_name(overrides)
            if name is None:
                continue
            if not (job / "summary.json").is_file():
                skipped.append(f"{job} ({' '.join(overrides)}): unfinished")
                continue
            dest = staging / name / f"{sweep.name}-{job.name}"
            shutil.copytree(job, dest, ignore=shutil.ignore_patterns("*.rrd", "*.tmp"))
            commands[dest.name] = sweep_cmd or run_command(overrides)
            dirs[name] = staging / name
    return dirs, commands, skipped


def condition(name: str, label: str, runs: list[Any], table_row: dict[str, Any], commands: dict[str, str]) -> dict:
    """Everything the READMEs say about one condition of one experiment, from its runs."""
    summaries = [r.summary for r in runs]
    n = len(runs)
    per_run = []
    for i, r in enumerate(runs):
        s = r.summary
        success, steps = behaviour(r.path)
        per_run.append({"seed": r.seed, "job": Path(r.path).name, "summary": s, "failure": greedy_failure(s),
                        "behaviour_success": success, "behaviour_steps": steps,
                        "energy_gap": table_row["final_energy_gap"]["values"][i],
                        "discounted_gap": table_row["final_discounted_gap"]["values"][i]})
    fails: dict[str, int] = {}
    for p in per_run:
        if p["failure"] != "reached":
            fails[p["failure"]] = fails.get(p["failure"], 0) + 1
    agents = {s.get("vectorized", {}).get("agents") for s in summaries}
    pct = name[7] if name.startswith("perturb") else None
    return {
        "experiment": name, "label": label,
        "paper_agent": (summaries[0]["agent"], summaries[0]["replay"]) == PAPER_AGENT,
        "n": n, "seeds": [r.seed for r in runs], "runs": per_run, "row": table_row,
        "paper": PAPER_TABLE3.get(int(pct)) if pct else None,
        "commands": sorted({commands[Path(r.path).name] for r in runs}),
        "sweeps": sorted({f"multirun/{_sweep_of(Path(r.path).name)}" for r in runs}),
        "frames": stats([float(s["frames"]) for s in summaries]),
        "episodes": [float(s["episodes"]) for s in summaries],
        "fails": fails,
        "behaviour_success": [p["behaviour_success"] for p in per_run if p["behaviour_success"] is not None],
        "behaviour_steps": [p["behaviour_steps"] for p in per_run if p["behaviour_steps"] is not None],
        "oracle": summaries[0]["oracle"],
        "vectorized_agents": sorted(a for a in agents if a),
        "setup": {"rovers": int(runs[0].config.env.num_envs), "starts": str(runs[0].config.env.start_mode),
                  "gamma": float(runs[0].config.agent.gamma)},
    }


# ---------------------------------------------------------------- prose, from the numbers

def _range(values: list[float], digits: int) -> str:
    return f"{min(values):,.{digits}f}–{max(values):,.{digits}f}" if values else "—"


def describe(c: dict[str, Any]) -> str:
    """One honest paragraph per condition, every clause computed from its runs."""
    n, row, ind = c["n"], c["row"], c["row"]["indicators"]
    frames = c["frames"]["values"]
    budget = f"{frames[0]:,.0f}" if len(set(frames)) == 1 else mean_sd(frames)
    parts = [f"**{_cap(c['label'])}** ({n} seed{'s' if n != 1 else ''}, {budget} frames each, "
             f"{mean_sd(c['episodes'])} episodes):"]
    fs = [v for v in ind["frames"]["values"] if v is not None]
    parts.append("no training episode reached the target in any seed;" if not fs else
                 f"first success in {seeds_text(len(fs), n)}, at {mean_sd(fs)} frames"
                 + (f" (range {_range(fs, 0)});" if len(fs) > 1 else ";"))
    reached, optimal = row["greedy_reached"], row["optimal"]
    if reached == 0:
        parts.append(f"no final greedy path reaches the target: {failures_prose(c['fails'], n)};")
    else:
        gap = [v for v in row["final_energy_gap"]["values"] if v is not None]
        parts.append(f"the final greedy path reaches the target in {seeds_text(reached, n)} (energy above the "
                     f"minimum: {mean_sd(gap, 2)}), min-energy optimal in {optimal}"
                     + (f"; {failures_prose(c['fails'], n)};" if c["fails"] else ";"))
    ce = [v for v in ind["episode"]["values"] if v is not None]
    parts.append("no greedy path converged (stayed the same, reaching the target, to the end)" if not ce else
                 f"the greedy path stayed the same, reaching the target, to the end from episode {mean_sd(ce)} in "
                 f"{seeds_text(len(ce), n)}")
    if c["behaviour_success"]:
        parts[-1] += (f"; the last {LAST} training episodes (ε-greedy) reached the target at a rate of "
                      f"{mean_sd(c['behaviour_success'], 2)} (range {_range(c['behaviour_success'], 2)}), median "
                      f"steps {mean_sd(c['behaviour_steps'])} against the min-energy path's "
                      f"{c['oracle']['min_energy_steps']}.")
    else:
        parts[-1] += "."
    return " ".join(parts)


def comparison(c: dict[str, Any]) -> str:
    """The paper's claims for this experiment against this condition's numbers."""
    n, row, ind, paper = c["n"], c["row"], c["row"]["indicators"], c["paper"]
    fs = [v for v in ind["frames"]["values"] if v is not None]
    out = [f"**{_cap(c['label'])}**:"]
    if not c["paper_agent"]:
        su = c["setup"]
        out.append(f"Not the paper's agent ({su['rovers']} rover{'s' if su['rovers'] != 1 else ''}, "
                   f"{su['starts']} starts, γ = {su['gamma']:g}); its episodes and frames count every rover's, so its "
                   "indicators do not measure what the paper's single rover from the fixed start does.")
    if paper:
        earlier = sum(v < paper["frames"] for v in fs)
        out.append(f"The paper's run found the target after {paper['frames']:,} frames; here first success in "
                   f"{seeds_text(len(fs), n)}, {earlier} of them sooner than that.")
    else:
        out.append(f"The paper reports that the agent finds the target (no Table 3 numbers for this map); here "
                   f"first success in {seeds_text(len(fs), n)}.")
    conv = ind["episode"]["reached"]
    most = max(c["episodes"])
    if paper:
        out.append(f"It converged at episode {paper['episode']:,}; here the greedy path converged in "
                   f"{seeds_text(conv, n)}, and "
                   + (f"no seed ran that many episodes within its budget (most: {most:,.0f})."
                      if most < paper["episode"] else
                      f"{sum(e >= paper['episode'] for e in c['episodes'])} of {n} seeds ran that many episodes."))
    else:
        out.append(f"It reports a converged path; here the greedy path converged in {seeds_text(conv, n)} "
                   f"(episodes run: {mean_sd(c['episodes'])}, most {most:,.0f}).")
    out.append(f"\"Converges to the optimal path\": the final greedy path is min-energy optimal in "
               f"{seeds_text(row['optimal'], n)}"
               + (f" and reaches the target at all in {row['greedy_reached']}." if row["greedy_reached"] else
                  "; no greedy path reaches the target."))
    if c["experiment"].startswith("perturb"):
        claim = _CHANGE[int(c["experiment"][7]) <= 2]
        out.append(f"The paper's §4.2.2: {claim}; " + (
            "that cannot be read here, since no greedy path reaches the target." if not row["greedy_reached"] else
            "compare the paths figure below with terrainB's."))
    if c["behaviour_success"]:
        out.append(f"Read as the behaviour the paper's steps-per-episode figures plot (last {LAST} ε-greedy "
                   f"episodes): success rate {mean_sd(c['behaviour_success'], 2)}, median steps "
                   f"{mean_sd(c['behaviour_steps'])} against the optimum's {c['oracle']['min_energy_steps']}.")
    dg = [v for v in row["final_discounted_gap"]["values"] if v is not None]
    out.append(f"Against the agent's own objective (γ-discounted return): gap {mean_sd(dg, 3)} to the optimum's "
               f"{c['oracle']['discounted_optimum']:.3f}.")
    return " ".join(out)


def _sweep_of(staged: str) -> str:
    """The sweep a staged job came from (``stage`` names it ``SWEEP-JOB``; Hydra's job names are numbers)."""
    return staged.rsplit("-", 1)[0]


def _cap(text: str) -> str:
    """A label at the start of a sentence: "The paper's agent"; ``agent=tabular`` stays as typed."""
    return text[:1].upper() + text[1:] if text.startswith("the ") else text


def _kind(png: str) -> str:
    """A figure's kind from its file name (``analysis`` names them ``STEM__KIND.png``)."""
    return png.removesuffix(".png").split("__")[-1]


def _paper(p: dict | None, key: str) -> str:
    return "—" if p is None else f"{p[key]:,}"


def _first(fs: dict | None) -> str:
    return "—" if fs is None else f"{fs['frames']:,} / {fs['seconds']:,.0f} s"


def _gap(v: float | None, digits: int) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def map_text(c: dict[str, Any], terrain: Any) -> str:
    lv = terrain.levels
    o = c["oracle"]
    return (f"{lv.shape[1]} × {lv.shape[0]} cells, levels {int(lv.min())} to {int(lv.max())}, "
            f"{int((lv < 0).sum())} cells below sea level"
            + (f", {len(terrain.perturbed)} perturbed" if terrain.perturbed else "")
            + f"; start {list(terrain.start)} → target {list(terrain.goal)} (cells). The oracle's min-energy path: "
            f"energy {o['min_energy']:g} in {o['min_energy_steps']} steps; its optimal γ-discounted return from the "
            f"start: {o['discounted_optimum']:.3f}" + ("" if o.get("discounted_reaches_goal", True) else
                                                       " (by a path that does not reach the target)") + ".")


def readme(name: str, conds: list[dict[str, Any]], result_dir: Path, terrain: Any, build_cmd: str) -> str:
    meta = EXPERIMENTS.get(name, {"title": name, "paper": ""})
    terrain_name = conds[0]["runs"][0]["summary"]["terrain"]
    refs = paper_figs(terrain_name)
    lines = [f"# {meta['title']}", "", f"**Paper:** {meta['paper']}", "",
             f"**The map here:** {map_text(conds[0], terrain)}", "",
             "**The paper's agent** (every `conf/exp/*.yaml` forces it): Table 2's Double DQN with a dueling head "
             "and prioritized replay (`double_dueling` / `prioritized`), one rover from the fixed start.", "",
             "## Commands", "",
             "Every number below comes from the runs these commands made (one sweep each; its other experiments "
             "are filed in their own folders), then `build.py`, which reads them with `python -m analysis` and "
             "`experiments/protocol/readings.py`'s behaviour reading:", "", "```bash"]
    for cmd in sorted({cmd for c in conds for cmd in c["commands"]}):
        lines.append(cmd)
    lines += [build_cmd, "```", ""]
    lines += [f"- {_cap(c['label'])}: {', '.join(f'`{s}`' for s in c['sweeps'])}" for c in conds]
    lines += ["",
              f"To rerun this experiment alone, give its sweep `+exp={name}` only: a sweep's jobs are independent "
              "runs (in the vectorised engine too, results per seed do not depend on which agents share a group).",
              "",
              "## Table 3's indicators", "",
              "1: frames to the first training episode that reached the target; 2: its wall seconds; 3: the episode "
              "from which the greedy path stayed the same, reaching the target, to the end. Mean ± sample sd over the "
              "seeds that reached it; the paper's values: Table 3 (terrain B perturbed, one run each), \"—\" where it "
              "gives none.", "",
              "| condition | sweep | seeds | 1: frames to first success | paper | 2: seconds to first success | "
              "paper | 3: converged episode | paper |", "|---|---|---|---|---|---|---|---|---|"]
    for c in conds:
        ind, p = c["row"]["indicators"], c["paper"]
        lines.append(f"| {c['label']} | {', '.join(c['sweeps'])} | {c['n']} | {indicator_cell(ind['frames'])} | "
                     f"{_paper(p, 'frames')} "
                     f"| {indicator_cell(ind['seconds'])} | {_paper(p, 'seconds')} | "
                     f"{indicator_cell(ind['episode'])} | {_paper(p, 'episode')} |")
    agents = sorted({a for c in conds for a in c["vectorized_agents"]})
    if agents:
        lines += ["", f"Seconds are the wall time of a process that trained {' or '.join(map(str, agents))} agents "
                  "at once (the vectorised engine) on a shared 2-core CPU: not comparable with the paper's single "
                  "run."]
    lines += ["", "## Converged? Two readings, and both gaps", "",
              f"Greedy: the final greedy path (ε = 0), the path the rover would fly. Behaviour: the last {LAST} "
              "training episodes (ε-greedy), which is what the paper's steps-per-episode figures plot. Energy gap: "
              "the greedy path's energy above the min-energy path (seeds whose path reaches the target); discounted "
              "gap: the oracle's optimal γ-discounted return minus the greedy episode's (the objective the agent "
              "optimises). The paper's figures show neither gap.", "",
              "| condition | greedy path reaches target | min-energy optimal | greedy fails by | "
              f"behaviour: success rate, last {LAST} | behaviour: median steps (optimum) | episodes | energy gap | "
              "discounted gap |", "|---|---|---|---|---|---|---|---|---|"]
    for c in conds:
        row, n = c["row"], c["n"]
        eg = [v for v in row["final_energy_gap"]["values"] if v is not None]
        dg = [v for v in row["final_discounted_gap"]["values"] if v is not None]
        eg_seeds = f" ({len(eg)} of {n})" if eg and len(eg) < n else ""
        lines.append(f"| {c['label']} | {row['greedy_reached']} of {n} | {row['optimal']} of {n} | "
                     f"{counts_text(c['fails'])} | {mean_sd(c['behaviour_success'], 2)} | "
                     f"{mean_sd(c['behaviour_steps'])} ({c['oracle']['min_energy_steps']}) | "
                     f"{mean_sd(c['episodes'])} | {mean_sd(eg, 2)}{eg_seeds} | "
                     f"{mean_sd(dg, 3)} |")
    lines += ["", "## In words", ""]
    lines += [f"- {describe(c)}" for c in conds]
    lines += ["", "## Comparison with the paper", ""]
    lines += [f"- {comparison(c)}" for c in conds]
    lines += ["", "## Per run", "",
              "| condition | seed | frames | episodes | wall s | first success (frames / s) | converged episode | "
              f"final greedy path | energy gap | discounted gap | behaviour: success, last {LAST} | "
              "behaviour: median steps |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in conds:
        for p in c["runs"]:
            s, g = p["summary"], p["summary"]["greedy"]
            path = (f"reaches, energy {g['energy']:g}, {g['steps']} steps" if g["reached"] else
                    f"{p['failure']} after {g['steps']} steps")
            conv = s["converged_episode"]
            lines.append(f"| {c['label']} | {p['seed']} | {s['frames']:,} | {s['episodes']:,} | "
                         f"{s['wall_seconds']:,.0f} | "
                         f"{_first(s['first_success'])} | {'—' if conv is None else f'{conv:,}'} | {path} | "
                         f"{_gap(p['energy_gap'], 2)} | {_gap(p['discounted_gap'], 3)} | "
                         f"{_gap(p['behaviour_success'], 2)} | {_gap(p['behaviour_steps'], 0)} |")
    lines += ["", "## Figures", "",
              "All in [`results/`](results/) (`python -m analysis`'s full report: "
              "[`results/report.md`](results/report.md); every run's summary: "
              "[`results/runs.json`](results/runs.json)).",
              ""]
    pngs = sorted(p.name for p in result_dir.glob("*.png"))
    for c in [None, *conds]:
        stem = "terrain_" if c is None else slug(c["row"]["condition"]) + "__"
        order = list(FIGURE_TEXT)
        mine = sorted((f for f in pngs if f.startswith(stem)),
                      key=lambda f: (order.index(_kind(f)) if _kind(f) in order else len(order), f))
        if c is not None:
            lines += [f"### {_cap(c['label'])}", ""]
        for f in mine:
            caption, ref = FIGURE_TEXT.get(_kind(f), (_kind(f), None))
            caption += f" (paper: {refs[ref]})" if ref and ref in refs else ""
            if _kind(f) == "levels" and terrain.perturbed:
                caption += f"; ☆: the {len(terrain.perturbed)} perturbed cells"
            lines += [f"**{caption}.**", "", f"![{_kind(f)}](results/{f})", ""]
    return "\n".join(lines)


def overview(conds: list[dict[str, Any]]) -> str:
    """The table of experiments/README.md: one row per experiment and condition."""
    lines = ["| experiment | condition | seeds | first success (frames) | paper | greedy path reaches target | "
             f"min-energy optimal | greedy converged | behaviour: success, last {LAST} | median steps (optimum) | "
             "episodes | discounted gap |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in conds:
        row, n, p = c["row"], c["n"], c["paper"]
        dg = [v for v in row["final_discounted_gap"]["values"] if v is not None]
        lines.append(f"| [{c['experiment']}]({c['experiment']}/README.md) | {c['label']} | {n} | "
                     f"{indicator_cell(row['indicators']['frames'])} | {_paper(p, 'frames')} | "
                     f"{row['greedy_reached']} of {n} | {row['optimal']} of {n} | "
                     f"{row['indicators']['episode']['reached']} of {n} | {mean_sd(c['behaviour_success'], 2)} | "
                     f"{mean_sd(c['behaviour_steps'])} ({c['oracle']['min_energy_steps']}) | "
                     f"{mean_sd(c['episodes'])} | {mean_sd(dg, 3)} |")
    for name in EXPERIMENTS:  # an experiment whose sweep has not finished is said to be missing, not left out
        if not any(c["experiment"] == name for c in conds):
            lines.append(f"| {name} | no finished run in the sweeps given to build.py |" + " |" * 10)
    return "\n".join(lines)


def sweeps_table(sweeps: list[Path], every: list[dict[str, Any]], commands: dict[str, str],
                 skipped: list[str]) -> str:
    """One row per sweep given to build.py: its command, what finished, the frames and the longest run."""
    lines = ["| sweep | command | finished runs | experiments | frames per run | longest run, wall s | unfinished |",
             "|---|---|---|---|---|---|---|"]
    for sweep in sweeps:
        mine = [(c["experiment"], p) for c in every for p in c["runs"] if p["job"].startswith(f"{sweep.name}-")]
        cmds = sorted({commands[p["job"]] for _, p in mine})
        frames = sorted({p["summary"]["frames"] for _, p in mine})
        frames_text = (f"{frames[0]:,}" if len(frames) == 1 else f"{frames[0]:,}–{frames[-1]:,}") if frames else "—"
        wall = max((p["summary"]["wall_seconds"] for _, p in mine), default=None)
        lines.append(f"| `multirun/{sweep.name}` | {'<br>'.join(f'`{c}`' for c in cmds) or '—'} | {len(mine)} | "
                     f"{', '.join(sorted({e for e, _ in mine})) or '—'} | {frames_text} | "
                     f"{'—' if wall is None else f'{wall:,.0f}'} | "
                     f"{sum(str(sweep) in s for s in skipped)} |")
    return "\n".join(lines)


def brief(every: list[dict[str, Any]]) -> str:
    """A few lines per condition label across the experiments, every number summed from the rows."""
    out = []
    for label in sorted({c["label"] for c in every}, key=lambda lb: (not lb.startswith("the paper's"), lb)):
        conds = [c for c in every if c["label"] == label]
        n = sum(c["n"] for c in conds)
        frames = sorted({f for c in conds for f in c["frames"]["values"]})
        budget = f"{frames[0]:,.0f} frames each" if len(frames) == 1 else f"{frames[0]:,.0f}–{frames[-1]:,.0f} frames"
        first = sum(c["row"]["indicators"]["frames"]["reached"] for c in conds)
        per_exp = ", ".join(f"{c['experiment']} {c['row']['indicators']['frames']['reached']}/{c['n']}" for c in conds)
        text = (f"- **{_cap(label)}** ({len(conds)} experiment{'s' if len(conds) != 1 else ''}, {n} runs, {budget}): "
                f"first success in {first} of {n} runs ({per_exp}); the final greedy path reaches the target in "
                f"{sum(c['row']['greedy_reached'] for c in conds)} of {n} and is min-energy optimal in "
                f"{sum(c['row']['optimal'] for c in conds)}; it converged (stayed the same, reaching the target, to "
                f"the end) in {sum(c['row']['indicators']['episode']['reached'] for c in conds)} of {n}.")
        rates = [(c["experiment"], statistics.fmean(c["behaviour_success"])) for c in conds if c["behaviour_success"]]
        if len(rates) == 1:
            text += f" Behaviour (last {LAST} ε-greedy episodes): mean success rate {rates[0][1]:.2f}."
        elif rates:
            lo, hi = min(rates, key=lambda x: x[1]), max(rates, key=lambda x: x[1])
            text += (f" Behaviour (last {LAST} ε-greedy episodes): mean success rate per experiment from "
                     f"{lo[1]:.2f} ({lo[0]}) to {hi[1]:.2f} ({hi[0]}).")
        papered = [(c, v) for c in conds if c["paper"] for v in c["row"]["indicators"]["frames"]["values"]]
        if papered:
            sooner = sum(v is not None and v < c["paper"]["frames"] for c, v in papered)
            text += (f" On B + 1–4 %, {sooner} of {len(papered)} runs found the target sooner than the paper's run "
                     "did (Table 3).")
        out.append(text)
    return "\n".join(out)


def run_record(run: Any) -> dict[str, Any]:
    """A run's entry in ``results/runs.json``: its summary and the behaviour reading of its last
    training episodes (from ``episodes.csv``, which is not committed: experiments/verdict.py reads
    the behaviour from here)."""
    success, steps = behaviour(Path(run.path))
    return {**{k: v for k, v in run.summary.items() if k != "run_name"},
            "behaviour": {"success_last": success, "median_steps_last": steps, "episodes_read": LAST}}


def replace_between(text: str, begin: str, end: str, new: str) -> str:
    """``text`` with what lies between the ``begin`` and ``end`` marker lines replaced by ``new``."""
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise SystemExit(f"error: experiments/README.md needs one '{begin}' line before one '{end}' line")
    head, rest = text.split(begin, 1)
    return head + begin + "\n" + new.rstrip("\n") + "\n" + end + rest.split(end, 1)[1]


def experiment_conditions(name: str, result: dict[str, Any], commands: dict[str, str]) -> list[dict[str, Any]]:
    """One entry per condition of an experiment (``analysis.report.report``'s rows, each with its own
    runs and the commands of just those runs): the paper's agent first, by budget, then other agents."""
    groups = result["collection"].groups()  # the analysis' label -> its runs; its rows carry the same labels
    conds = []
    for row in result["rows"]:
        runs = groups[row["condition"]]
        first = runs[0].summary
        label = condition_label(first["agent"], first["replay"], runs[0].overrides)
        seeds = [r.seed for r in runs]
        twice = sorted({s for s in seeds if seeds.count(s) > 1})
        if twice:  # one condition from two sweeps: its replicates would be counted twice as seeds
            where = sorted({f"multirun/{_sweep_of(Path(r.path).name)}" for r in runs if r.seed in twice})
            raise SystemExit(f"error: {name}: {label}: seed(s) {twice} in more than one sweep ({', '.join(where)}); "
                             "give build.py one of them")
        conds.append(condition(name, label, runs, row, commands))
    labels = [c["label"] for c in conds]
    for c in conds:  # the same condition from two sweeps (kept apart by the analysis): name each by its sweep
        if labels.count(c["label"]) > 1:
            c["label"] += f" ({', '.join(c['sweeps'])})"
    return sorted(conds, key=lambda c: (not c["paper_agent"], c["frames"]["mean"], c["label"]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweeps", nargs="+", type=Path)
    parser.add_argument("--staging", type=Path, default=Path("/tmp/hopper_experiments_staging"))
    args = parser.parse_args()
    dirs, commands, skipped = stage(args.sweeps, args.staging)
    for s in skipped:
        print(f"skipped: {s}", file=sys.stderr)
    build_cmd = "python experiments/build.py " + " ".join(f"multirun/{s.name}" for s in args.sweeps)
    every: list[dict[str, Any]] = []
    order = list(EXPERIMENTS)  # the paper's order, §4.1 to §4.2.2; any other experiment after them
    for name in sorted(dirs, key=lambda n: (order.index(n) if n in order else len(order), n)):
        out = EXP_DIR / name / "results"
        if out.exists():
            shutil.rmtree(out)
        result = report(dirs[name], out)
        conds = experiment_conditions(name, result, commands)
        runs_all = sorted(result["collection"].runs, key=lambda r: (r.summary["agent"], r.summary["seed"]))
        (out / "runs.json").write_text(json.dumps([run_record(r) for r in runs_all], indent=1) + "\n")
        terrain = make_terrain(result["collection"].runs[0].config.terrain)
        (EXP_DIR / name / "README.md").write_text(readme(name, conds, out, terrain, build_cmd) + "\n")
        every += conds
        print(f"{name}: {len(runs_all)} runs, {len(conds)} condition(s) -> {EXP_DIR / name}")
    readme_path = EXP_DIR / "README.md"
    text = replace_between(readme_path.read_text(), README_BEGIN, README_END, overview(every) + "\n\n" + brief(every))
    text = replace_between(text, SWEEPS_BEGIN, SWEEPS_END, sweeps_table(args.sweeps, every, commands, skipped))
    readme_path.write_text(text)
    all_out = EXP_DIR / "results_all"
    if all_out.exists():
        shutil.rmtree(all_out)
    report(args.staging, all_out, figures=False)
    (all_out / "machine.txt").write_text(f"{platform.platform()} python {platform.python_version()}\n")
    # VERDICT.md's numbers from the tables just written (the stats extra; one line if it is missing)
    import verdict  # noqa: PLC0415 -- experiments/verdict.py, only here: the READMEs above need no stats extra

    return verdict.main([])


if __name__ == "__main__":
    sys.exit(main())
