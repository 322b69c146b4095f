"""Build ``experiments/positive_control/`` (README.md, convergence.png) from the positive-control sweeps.

    python experiments/positive_control/build.py [SWEEPS_ROOT] [--out DIR]

``SWEEPS_ROOT`` (default ``multirun/positive_control``, as ``run.py`` writes it) holds one sweep
directory per gamma and ``commands.json`` (each sweep's command and wall time). Every job directory
with a ``summary.json`` is read; d is the oracle's min-energy steps from the job's start
(``summary.json``'s ``oracle.min_energy_steps``), gamma is the job's ``agent.gamma`` override
(``.hydra/overrides.yaml``; 0.9, the paper's, when absent). Per (d, gamma):

- **reached**: seeds whose final greedy path (ε = 0) reaches the goal (``greedy.reached``);
- **optimal**: seeds whose final greedy path is min-energy optimal (``optimal``: the oracle's
  energy; it may take more steps than the oracle, ``steps_ratio``);
- **behaviour success**: the ``success`` column of ``episodes.csv`` over the last 20 % of each
  seed's training episodes (at least one episode), mean over seeds (min-max in brackets);
- **first success**: the median of ``first_success.frames`` over the seeds that had one, and k of n.

Jobs without ``summary.json`` (unfinished) are counted and listed, not read.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
from dataclasses import dataclass
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
TAIL = 0.2  # the share of the last training episodes whose success rate is the behaviour


@dataclass(frozen=True)
class Job:
    path: Path
    d: int
    gamma: float
    seed: int
    start: tuple[int, int]
    frames: int
    reached: bool
    optimal: bool
    steps_ratio: float | None
    tail_success: float
    first_success: int | None
    aggregate_fps: float | None = None


@dataclass(frozen=True)
class Cell:
    n: int
    reached: int
    optimal: int
    tail_success: float
    tail_min: float
    tail_max: float
    first_k: int
    first_median: float | None


def _overrides(job_dir: Path) -> dict[str, str]:
    f = job_dir / ".hydra" / "overrides.yaml"
    if not f.exists():
        return {}
    items = yaml.safe_load(f.read_text()) or []
    return dict(item.split("=", 1) for item in items if "=" in item)


def tail_success(episodes_csv: Path, tail: float = TAIL) -> float:
    """Mean of the ``success`` column over the last ``tail`` share of the episodes (at least one)."""
    with episodes_csv.open() as f:
        success = [int(float(row["success"])) for row in csv.DictReader(f)]
    if not success:
        return 0.0
    k = max(1, math.ceil(tail * len(success)))
    return sum(success[-k:]) / k


def read_job(job_dir: Path) -> Job:
    s = json.loads((job_dir / "summary.json").read_text())
    ov = _overrides(job_dir)
    first = s.get("first_success")
    return Job(
        path=job_dir,
        d=int(s["oracle"]["min_energy_steps"]),
        gamma=float(ov.get("agent.gamma", 0.9)),
        seed=int(s["seed"]),
        start=tuple(s["oracle"]["min_energy_path"][0]),
        frames=int(s["frames"]),
        reached=bool(s["greedy"]["reached"]),
        optimal=bool(s["optimal"]),
        steps_ratio=s.get("steps_ratio"),
        tail_success=tail_success(job_dir / "episodes.csv"),
        first_success=None if not first else int(first["frames"]),
        aggregate_fps=(s.get("vectorized") or {}).get("aggregate_frames_per_second"),
    )


def collect(root: Path) -> tuple[list[Job], list[Path]]:
    """Every finished job under ``root`` (searched recursively), and the job directories left unfinished."""
    jobs, unfinished = [], []
    for over in sorted(root.rglob(".hydra/overrides.yaml")):
        job_dir = over.parent.parent
        if (job_dir / "summary.json").exists():
            jobs.append(read_job(job_dir))
        else:
            unfinished.append(job_dir)
    return jobs, unfinished


def table(jobs: list[Job]) -> dict[tuple[int, float], Cell]:
    groups: dict[tuple[int, float], list[Job]] = {}
    for j in jobs:
        groups.setdefault((j.d, j.gamma), []).append(j)
    out = {}
    for key, js in sorted(groups.items()):
        tails = [j.tail_success for j in js]
        firsts = [j.first_success for j in js if j.first_success is not None]
        out[key] = Cell(n=len(js), reached=sum(j.reached for j in js), optimal=sum(j.optimal for j in js),
                        tail_success=sum(tails) / len(tails), tail_min=min(tails), tail_max=max(tails),
                        first_k=len(firsts), first_median=statistics.median(firsts) if firsts else None)
    return out


def _first(c: Cell) -> str:
    if c.first_median is None:
        return f"never (0/{c.n})"
    return f"{c.first_median:,.0f} ({c.first_k}/{c.n})".replace(",", " ")


def markdown_table(cells: dict[tuple[int, float], Cell], starts: dict[int, tuple[int, int]]) -> str:
    lines = ["| d (steps to goal) | start [x, y] | γ | greedy path reaches goal | min-energy optimal | "
             "behaviour success, last 20 % of episodes: mean [min, max] | first success, median frame (k/n) |",
             "|---:|---|---:|---:|---:|---|---|"]
    for (d, gamma), c in sorted(cells.items()):
        start = starts.get(d)
        lines.append(f"| {d} | {list(start) if start else '?'} | {gamma:g} | {c.reached}/{c.n} | {c.optimal}/{c.n} | "
                     f"{c.tail_success:.2f} [{c.tail_min:.2f}, {c.tail_max:.2f}] | {_first(c)} |")
    return "\n".join(lines)


def figure(cells: dict[tuple[int, float], Cell], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for gamma in sorted({g for _, g in cells}):
        ds = sorted(d for d, g in cells if g == gamma)
        ax.plot(ds, [cells[d, gamma].reached / cells[d, gamma].n for d in ds], marker="o", label=f"γ = {gamma:g}")
        ax.plot(ds, [cells[d, gamma].optimal / cells[d, gamma].n for d in ds], marker="x", ls=":",
                color=ax.lines[-1].get_color(), alpha=0.7)
    ax.set_xlabel("d: min-energy steps from the start to the goal (terrain B)")
    ax.set_ylabel("share of seeds")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title("final greedy path reaches the goal (solid); min-energy optimal (dotted)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def statement(cells: dict[tuple[int, float], Cell]) -> str:
    """What the table shows, in words derived from its numbers."""
    out = []
    for gamma in sorted({g for _, g in cells}):
        row = sorted((d, c) for (d, g), c in cells.items() if g == gamma)
        parts = ", ".join(f"d = {d}: {c.reached}/{c.n}" for d, c in row)
        all_reach = [d for d, c in row if c.reached == c.n]
        none_reach = [d for d, c in row if c.reached == 0]
        tail = ", ".join(f"{c.tail_success:.2f}" for _, c in row)
        s = f"- γ = {gamma:g}: greedy path reaches the goal in {parts}"
        every = ", ".join(map(str, all_reach))
        s += f" (every seed at d ∈ {{{every}}}" if all_reach else " (no d where every seed does"
        s += f"; no seed at d ∈ {{{', '.join(map(str, none_reach))}}})." if none_reach else "; some seed at every d)."
        s += f" Behaviour success over the last 20 % of episodes, by d: {tail}."
        out.append(s)
    total = {d: (sum(c.reached for (dd, _), c in cells.items() if dd == d),
                 sum(c.n for (dd, _), c in cells.items() if dd == d)) for d in sorted({d for d, _ in cells})}
    out.append("- All γ together, greedy path reaches the goal: "
               + ", ".join(f"d = {d}: {k}/{n}" for d, (k, n) in total.items()) + ".")
    return "\n".join(out)


def _fps(jobs: list[Job]) -> str:
    fps = [j.aggregate_fps for j in jobs if j.aggregate_fps]
    return f"{statistics.median(fps):,.0f}".replace(",", " ") if fps else "?"


def _hours(jobs: list[Job], frames: float) -> str:
    fps = [j.aggregate_fps for j in jobs if j.aggregate_fps]
    return f"about {frames / statistics.median(fps) / 3600:.1f} h" if fps else "hours"


def _commands(root: Path) -> list[dict]:
    f = root / "commands.json"
    return json.loads(f.read_text()) if f.exists() else []


def readme(cells: dict[tuple[int, float], Cell], jobs: list[Job], unfinished: list[Path], commands: list[dict],
           root_label: str) -> str:
    starts = {j.d: j.start for j in jobs}
    seeds = sorted({j.seed for j in jobs})
    frames = sorted({j.frames for j in jobs})
    drivers = list(dict.fromkeys(c.get("driver", "python experiments/positive_control/run.py").strip()
                                 for c in commands))
    cmd_lines = "\n".join(c["command"] for c in commands) or "(no commands.json found)"
    walls = "\n".join(f"| {c['gamma']:g} | {c['wall_seconds']:.0f} | {c['rc']} | {c.get('finished_utc', '')} |"
                      for c in commands)
    total_wall = sum(c["wall_seconds"] for c in commands)
    unf = ("\n\nUnfinished jobs (no `summary.json`, not in the table): "
           + ", ".join(f"`{p.relative_to(p.parents[1])}`" for p in unfinished) + ".") if unfinished else ""
    return f"""# Positive control: does the paper's agent converge from short horizons? (issue 22 §1)

**Question.** The verdict ([`../VERDICT.md`](../VERDICT.md)) is that the paper's agent (Double DQN +
dueling head + prioritized replay, Table 2's settings) never converges to a greedy path that
reaches the goal on the 55-step terrain B route. Is that the implementation, or the horizon? Here
the same agent (`+exp=terrainB`, its defaults) starts on terrain B's min-energy route d steps
before the goal, d ∈ {{{", ".join(str(d) for d in sorted(starts))}}} (55: the original start), for
γ ∈ {{{", ".join(f"{g:g}" for g in sorted({g for _, g in cells}))}}}. If the implementation is
sound, the greedy path should reach the goal, and be min-energy optimal, from the short starts.

**Start cells.** `starts.start_cell(d)`: the cell d steps before the goal on the oracle's
min-energy path from B's start [4, 27] to [23, 3] (55 steps, energy 0.4). Cells are `[x, y]`
(column, row), the convention of `terrain.start`; `python -m hopper_rl.plan +exp=terrainB
terrain.start=[x,y]` gives a d-step plan from each ({", ".join(f"d = {d}: {list(c)}" for d, c in
sorted(starts.items()))}), which `tests/test_positive_control.py` checks.

## What ran

{len(jobs)} finished jobs: seeds {seeds[0] if seeds else '-'}–{seeds[-1] if seeds else '-'} ({len(seeds)} seeds),
{", ".join(f"{f:,}".replace(",", " ") for f in frames)} frames each, one vectorised sweep per γ
(`hydra/launcher=vectorized`: the seeds × starts of one γ are one group of agents in one process),
run one after another at `nice -n 19`, on this 2-core machine while other work shared it. Run
directories: `{root_label}/` (gitignored, not committed). The driver (it computes the start cells,
runs each γ's sweep and logs its command and wall time in `{root_label}/commands.json`):

```bash
{chr(10).join("nice -n 19 " + d for d in drivers)}
```

and the sweeps it ran, in order:

```bash
{cmd_lines}
python experiments/positive_control/build.py {root_label}
```

| γ | wall seconds | exit | finished (UTC) |
|---:|---:|---:|---|
{walls}

Total wall: {total_wall:.0f} s.{unf}

**Reduced from the issue's grid.** The issue asks for 10 seeds × 200 000 frames per (d, γ)
(150 runs, 30 M frames); at the {_fps(jobs)} aggregate frames/s measured here in one vectorised
process that is {_hours(jobs, 30e6)} of training, more than this session had. This grid has
{len(seeds)} seeds × {", ".join(f"{f:,}".replace(",", " ") for f in frames)} frames
({sum(j.frames for j in jobs) / 1e6:.1f} M frames). The budget matters most at d = 55: the paper's
first successes came at 110 k–180 k frames and this repository's (200 k-frame protocol) at
35 k–87 k, so "not reached at d = 55" here is no evidence beyond the verdict's own 200 k and 1 M
runs; the short starts are where this control has power.

## Results

{markdown_table(cells, starts)}

![greedy path reaches the goal, against d](convergence.png)

`convergence.png`: the share of seeds whose final greedy path reaches the goal (solid) and is
min-energy optimal (dotted), against d, one colour per γ.

**What the table shows.**

{statement(cells)}
"""


def build(root: Path, out: Path, root_label: str | None = None) -> dict[tuple[int, float], Cell]:
    jobs, unfinished = collect(root)
    if not jobs:
        raise SystemExit(f"error: no finished job (summary.json) under {root}")
    cells = table(jobs)
    out.mkdir(parents=True, exist_ok=True)
    figure(cells, out / "convergence.png")
    label = root_label or _label(root)
    (out / "README.md").write_text(readme(cells, jobs, unfinished, _commands(root), label))
    return cells


def _label(root: Path) -> str:
    try:
        return str(root.resolve().relative_to(ROOT))
    except ValueError:
        return root.name


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("root", nargs="?", default=str(ROOT / "multirun" / "positive_control"))
    p.add_argument("--out", default=str(HERE))
    a = p.parse_args(argv)
    cells = build(Path(a.root), Path(a.out))
    print(markdown_table(cells, {}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
