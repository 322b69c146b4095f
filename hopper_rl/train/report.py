"""The one-screen summary printed at the end of a run: greedy path against the oracle."""

from __future__ import annotations

from pathlib import Path


def _fmt(v: object) -> str:
    return "—" if v is None else str(v)


def format_summary(s: dict, run_dir: Path) -> str:
    g, o, fs = s["greedy"], s["oracle"], s["first_success"]
    verdict = "OPTIMAL (min energy)" if s["optimal"] else ("reaches goal, not optimal" if g["reached"]
                                                           else "does NOT reach the goal")
    lines = [
        f"hopper_rl  {s['agent']} / {s['replay']} replay on {s['terrain']}  (seed {s['seed']})",
        f"  frames {s['frames']}  episodes {s['episodes']}  updates {s['updates']}  "
        f"wall {s['wall_seconds']:.1f} s  ({s['frames_per_second']:.0f} frames/s)",
        "  first success: " + ("never" if fs is None else
                               f"episode {fs['episode']}, frame {fs['frames']}, {fs['seconds']:.1f} s"),
        f"  converged episode: {_fmt(s['converged_episode'])}",
        f"  greedy path : {verdict}",
        f"      energy {_fmt(g['energy'])}  steps {g['steps']}  discounted return {g['discounted_return']:.4f}",
        *([f"      gaps to the oracle: energy {_fmt(s['gaps']['energy'])}  "
           f"discounted {s['gaps']['discounted']:.4f}"] if s.get("gaps") else []),
        f"  oracle      : energy {o['min_energy']}  steps {o['min_energy_steps']}  "
        f"discounted optimum {o['discounted_optimum']:.4f}"
        + ("" if o["discounted_reaches_goal"] else " (the discounted optimum never goes)"),
        f"  outputs in {run_dir}",
    ]
    return "\n".join(lines)


# Jiang et al. 2020, Table 3: terrain B with k % of its cells perturbed (one run each, an i7 at
# 2.2 GHz). analysis/ imports it from here.
PAPER_TABLE3 = {1: {"frames": 123982, "seconds": 261, "episode": 4296},
                2: {"frames": 109978, "seconds": 236, "episode": 4720},
                3: {"frames": 116895, "seconds": 240, "episode": 6238},
                4: {"frames": 180504, "seconds": 450, "episode": 7665}}


def _read_json(path: Path) -> dict | None:
    import json

    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def shown_path(path: Path) -> str:
    """``path`` relative to the working directory when it lies below it (shorter commands)."""
    import os

    try:
        return os.path.relpath(path) if Path(path).resolve().is_relative_to(Path.cwd()) else str(path)
    except ValueError:
        return str(path)


def _jobs(names: list[str]) -> str:
    """``jobs 0-7`` for consecutive job numbers (a sweep's usual case), else ``jobs 0, 2, 5``."""
    nums = [int(n) for n in names if n.isdigit()]
    if len(names) > 2 and len(nums) == len(names) and nums == list(range(nums[0], nums[0] + len(nums))):
        return f"jobs {nums[0]}-{nums[-1]}"
    return ("job " if len(names) == 1 else "jobs ") + ", ".join(names)


def format_planner_lines(rows: list[dict], checkpoint: Path) -> list[str]:
    """The end screen's lines for a planner scored on the sweep's maps
    (:func:`hopper_rl.train.planner_eval.sweep_maps`): per map, its greedy path's energy and steps
    beside the oracle's optimum and the verdict, as measured, and the command that prints the same."""
    lines = [f"  beside it : this repo's pre-trained planner ({shown_path(checkpoint)}), zero-shot on the jobs' map(s) "
             "and rewards (the paper's maps were kept out of its training)"]
    for r in rows:
        if "more_maps" in r:
            lines.append(f"              ({r['more_maps']} more map(s) not scored: python -m hopper_rl.evaluate does)")
            continue
        jobs = _jobs(r["jobs"])
        if "skipped" in r:
            lines.append(f"  planner   : {r['terrain']} ({jobs}): not scored: {r['skipped']}")
            continue
        m = r["score"]
        if m["exact"]:
            verdict = "min-energy OPTIMAL" + ("" if m["same_steps"] else " (energy; more steps than the oracle's)")
        elif m["reached"]:
            verdict = f"reaches the goal, NOT optimal (+{m['energy'] - m['optimal_energy']:.3g} energy)"
        else:
            verdict = "does NOT reach the goal"
        path = f"energy {m['energy']} in {m['steps']} steps" if m["reached"] else f"no path ({m['steps']} steps)"
        optimum = "no path to the goal" if m["optimal_energy"] is None else \
            f"{m['optimal_energy']} in {m['optimal_steps']} steps"
        lines.append(f"  planner   : {r['terrain']} ({jobs}): {path}; oracle {optimum}: {verdict}")
        lines.append(f"              the same, as JSON: {r['command']}")
    return lines


def format_sweep_summary(job_dirs: list[Path], sweep_dir: Path, planner: list[str] | None = None) -> str:
    """The end screen of a sweep: what was trained, every job against the exact optimum and (for
    Table 3's experiments) the paper, ``planner``'s lines (:func:`format_planner_lines`) when given,
    where the recordings are, and the command that shows them."""
    import re
    import sys

    rows, done = [], []
    for d in job_dirs:
        s = _read_json(d / "summary.json")
        if s is not None:
            done.append(s)
            fs = s["first_success"]
            g = s["greedy"]
            verdict = "OPTIMAL" if s["optimal"] else ("reaches, not optimal" if g["reached"] else "does not reach")
            gap = "" if g["energy"] is None else f" (+{g['energy'] - s['oracle']['min_energy']:.3g})"
            rows.append(f"  {d.name:>4}  {s['seed']:>4}  {s['frames']:>8}  "
                        f"{'never' if fs is None else 'frame ' + str(fs['frames']):>14}  {verdict:<20}  "
                        f"{_fmt(g['energy'])}{gap if g['energy'] is not None and not s['optimal'] else ''}")
            continue
        failed, interrupted = _read_json(d / "failed.json"), _read_json(d / "interrupted.json")
        why = (f"failed: {failed['error']}" if failed else
               f"interrupted at frame {interrupted['frames']} (resume=true continues it)" if interrupted else
               "no summary.json (crashed, killed or still running)")
        rows.append(f"  {d.name:>4}  {'':>4}  {'':>8}  {'':>14}  {why}")
    lines = [f"hopper_rl sweep: {len(job_dirs)} job(s) in {shown_path(sweep_dir)}"]
    if done:
        what = sorted({f"{s['agent']} / {s['replay']} replay on {s['terrain']}" for s in done})
        lines.append("  trained   : " + "; ".join(what))
        oracles = sorted({(s["terrain"], s["oracle"]["min_energy"], s["oracle"]["min_energy_steps"]) for s in done})
        lines += [f"  optimum   : {t}: min energy {e} in {n} steps (exact, from the oracle)" for t, e, n in oracles]
        for t in sorted({s["terrain"] for s in done}):
            m = re.fullmatch(r"B\+(\d)%", t)
            if m and int(m.group(1)) in PAPER_TABLE3:
                p = PAPER_TABLE3[int(m.group(1))]
                lines.append(f"  the paper : {t}, its agent, one run: first success at frame {p['frames']} "
                             f"({p['seconds']} s), path converged at episode {p['episode']} (Table 3)")
    lines.append(f"  {'job':>4}  {'seed':>4}  {'frames':>8}  {'first success':>14}  {'greedy path':<20}  energy")
    lines += rows
    if done:
        reached = sum(s["greedy"]["reached"] for s in done)
        optimal = sum(s["optimal"] for s in done)
        first = [s["first_success"]["frames"] for s in done if s["first_success"]]
        lines.append(f"  outcome   : {reached} of {len(done)} finished job(s) have a greedy path to the goal, "
                     f"{optimal} of them min-energy optimal; {len(first)} of {len(done)} reached the goal in training"
                     + (f" (first at frame {min(first)})" if first else ""))
        budget = max(s["frames"] for s in done)
        paper = [PAPER_TABLE3[int(m.group(1))]["frames"] for s in done
                 if (m := re.fullmatch(r"B\+(\d)%", s["terrain"])) and int(m.group(1)) in PAPER_TABLE3]
        if paper and not reached and budget < min(paper):
            lines.append(f"              expected at {budget} frames: the paper's agent first reached this goal at "
                         f"frame {min(paper)}, {min(paper) / budget:.1f}x this budget "
                         f"(more: collector.total_frames=200000)")
    lines += planner or []
    recorded = sum((d / "recording.rrd").is_file() for d in job_dirs)
    if not recorded:  # record.mode=off: nothing to point at
        lines.append("  recordings: none in the job directories (record.mode=off writes none)")
        return "\n".join(lines)
    py = shown_path(Path(sys.executable))
    lines.append(f"  recordings: {shown_path(sweep_dir)}/<job>/recording.rrd, {recorded} of {len(job_dirs)} job(s)")
    lines.append(f"  all jobs in one view: {py} -m analysis.view {shown_path(sweep_dir)}   "
                 f"(writes {shown_path(sweep_dir)}/sweep.rrd and prints the command that opens it)")
    return "\n".join(lines)
