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
import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from starts import gamma_optimum  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
TAIL = 0.2  # the share of the last training episodes whose success rate is the behaviour
DISCOUNTED_TOL = 1e-6  # a greedy path this close to the oracle's optimal γ-discounted return is γ-optimal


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
    energy_gap: float | None = None  # the greedy path's energy above the oracle's minimum, when it reaches
    discounted_gap: float | None = None  # the oracle's optimal γ-discounted return minus the greedy path's
    ever_reached: bool | None = None  # the greedy path reached the goal at some evaluation (evals.csv); None: no file
    min_energy: float | None = None  # the oracle's minimum energy from the start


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
    gap_median: float | None = None  # over the seeds whose greedy path reaches the goal
    gap_max: float | None = None
    gamma_optimal: int = 0  # seeds whose greedy path is γ-optimal: discounted gap within DISCOUNTED_TOL
    ever_reached: int = 0  # seeds whose greedy path reached the goal at some evaluation during training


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


def ever_reached(evals_csv: Path) -> bool | None:
    """Whether any greedy evaluation during training (``evals.csv``, every ``eval.every_frames``) reached the goal."""
    if not evals_csv.exists():
        return None
    with evals_csv.open() as f:
        return any(int(float(row["reached"])) for row in csv.DictReader(f))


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
        energy_gap=(s.get("gaps") or {}).get("energy") if s["greedy"]["reached"] else None,
        discounted_gap=(s.get("gaps") or {}).get("discounted"),
        ever_reached=ever_reached(job_dir / "evals.csv"),
        min_energy=s["oracle"].get("min_energy"),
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
        gaps = [j.energy_gap for j in js if j.energy_gap is not None]
        out[key] = Cell(n=len(js), reached=sum(j.reached for j in js), optimal=sum(j.optimal for j in js),
                        tail_success=sum(tails) / len(tails), tail_min=min(tails), tail_max=max(tails),
                        first_k=len(firsts), first_median=statistics.median(firsts) if firsts else None,
                        gap_median=statistics.median(gaps) if gaps else None, gap_max=max(gaps) if gaps else None,
                        gamma_optimal=sum(j.reached and j.discounted_gap is not None
                                          and j.discounted_gap <= DISCOUNTED_TOL for j in js),
                        ever_reached=sum(bool(j.ever_reached) for j in js))
    return out


def _first(c: Cell) -> str:
    if c.first_median is None:
        return f"never (0/{c.n})"
    return f"{c.first_median:,.0f} ({c.first_k}/{c.n})".replace(",", " ")


def _gap(c: Cell) -> str:
    return "—" if c.gap_median is None else f"{c.gap_median:.3g} [{c.gap_max:.3g}]"


def markdown_table(cells: dict[tuple[int, float], Cell], starts: dict[int, tuple[int, int]],
                   optima: dict[tuple[int, float], tuple[int, float] | None] | None = None) -> str:
    """One row per (d, γ). ``optima``: the oracle's γ-optimal path (steps, energy) per (d, γ), if known."""
    optima = optima or {}
    lines = ["| d (steps to goal) | start [x, y] | γ | oracle's γ-optimal path: steps, energy | "
             "greedy path reached the goal at some evaluation | final greedy path reaches goal | "
             "γ-optimal (the agent's objective) | min-energy optimal | "
             "energy above the minimum, reaching seeds: median [max] | "
             "behaviour success, last 20 % of episodes: mean [min, max] | first success, median frame (k/n) |",
             "|---:|---|---:|---|---:|---:|---:|---:|---|---|---|"]
    for (d, gamma), c in sorted(cells.items()):
        start = starts.get(d)
        opt = optima.get((d, gamma))
        lines.append(f"| {d} | {list(start) if start else '?'} | {gamma:g} | "
                     f"{'?' if opt is None else f'{opt[0]}, {opt[1]:g}'} | "
                     f"{c.ever_reached}/{c.n} | {c.reached}/{c.n} | "
                     f"{c.gamma_optimal}/{c.n} | {c.optimal}/{c.n} | "
                     f"{_gap(c)} | {c.tail_success:.2f} [{c.tail_min:.2f}, {c.tail_max:.2f}] | {_first(c)} |")
    return "\n".join(lines)


def figure(cells: dict[tuple[int, float], Cell], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gammas = sorted({g for _, g in cells})
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.0), sharey=True)
    panels = [("final greedy path reaches the goal", lambda c: c.reached),
              ("final greedy path is γ-optimal (the agent's objective)", lambda c: c.gamma_optimal)]
    for ax, (title, count) in zip(axes, panels, strict=True):
        for i, gamma in enumerate(gammas):
            ds = sorted(d for d, g in cells if g == gamma)
            shift = (i - (len(gammas) - 1) / 2) * 0.6  # keep equal points of different γ apart
            ax.plot([d + shift for d in ds], [count(cells[d, gamma]) / cells[d, gamma].n for d in ds],
                    marker="o", label=f"γ = {gamma:g}")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("d: min-energy steps from the start to the goal (terrain B)")
        ax.set_xticks(sorted({d for d, _ in cells}))
        ax.grid(alpha=0.3)
    n = sorted({c.n for c in cells.values()})
    axes[0].set_ylabel(f"share of seeds (n = {', '.join(map(str, n))} per point)")
    axes[0].set_ylim(-0.05, 1.05)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def statement(cells: dict[tuple[int, float], Cell]) -> str:
    """What the table shows, in words derived from its numbers."""
    out = []
    for gamma in sorted({g for _, g in cells}):
        row = sorted((d, c) for (d, g), c in cells.items() if g == gamma)
        reach = ", ".join(f"{c.reached}/{c.n}" for _, c in row)
        gopt = ", ".join(f"{c.gamma_optimal}/{c.n}" for _, c in row)
        mopt = ", ".join(f"{c.optimal}/{c.n}" for _, c in row)
        tail = ", ".join(f"{c.tail_success:.2f}" for _, c in row)
        ds = ", ".join(str(d) for d, _ in row)
        ever = ", ".join(f"{c.ever_reached}/{c.n}" for _, c in row)
        out.append(f"- γ = {gamma:g}, d = {ds}: final greedy path reaches the goal in {reach} seeds (at some "
                   f"evaluation during training: {ever}); γ-optimal in {gopt}; "
                   f"min-energy optimal in {mopt}; behaviour success over the last 20 % of episodes {tail}.")
    by_d: dict[int, list[Cell]] = {}
    for (d, _), c in cells.items():
        by_d.setdefault(d, []).append(c)
    out.append("- All γ together, greedy path reaches the goal: "
               + ", ".join(f"d = {d}: {sum(c.reached for c in cs)}/{sum(c.n for c in cs)}"
                           for d, cs in sorted(by_d.items()))
               + "; γ-optimal: "
               + ", ".join(f"d = {d}: {sum(c.gamma_optimal for c in cs)}/{sum(c.n for c in cs)}"
                           for d, cs in sorted(by_d.items())) + ".")
    return "\n".join(out)


def _set(ds: list[int]) -> str:
    return "{" + ", ".join(map(str, ds)) + "}"


def reading(cells: dict[tuple[int, float], Cell], optima: dict[tuple[int, float], tuple[int, float] | None],
            min_energy: dict[int, float]) -> str:
    """The table's plain reading: where the greedy path converges, what the oracle's γ-optimum is, what is lost."""
    out = []
    gammas = sorted({g for _, g in cells})
    for gamma in gammas:
        row = sorted((d, c) for (d, g), c in cells.items() if g == gamma)
        most = [d for d, c in row if 2 * c.reached >= c.n and c.reached]
        none = [d for d, c in row if c.reached == 0]
        n_short = sum(c.n for d, c in row if d in most)
        k_short = sum(c.reached for d, c in row if d in most)
        g_short = sum(c.gamma_optimal for d, c in row if d in most)
        if most:
            some = [(d, c) for d, c in row if d not in most and d not in none]
            mid = (f", in fewer at d ∈ {_set([d for d, _ in some])} ("
                   + ", ".join(f"{c.reached}/{c.n}" for _, c in some) + ")") if some else ""
            tail = f", and in no seed at d ∈ {_set(none)}" if none else ""
            out.append(f"**γ = {gamma:g}: converges from the short starts.** The final greedy path reaches the goal "
                       f"in at least half the seeds at d ∈ {_set(most)} ({k_short}/{n_short} runs, {g_short} of them "
                       f"exactly γ-optimal){mid}{tail}.")
        else:
            ever = sum(c.ever_reached for _, c in row)
            n = sum(c.n for _, c in row)
            out.append(f"**γ = {gamma:g}: no convergence at any d within the budget.** The final greedy path reaches "
                       f"the goal in {sum(c.reached for _, c in row)}/{n} runs; a greedy evaluation during training "
                       f"did in {ever}/{n} (the path was found and then lost).")
    differ = sorted({d for (d, g), opt in optima.items() if opt is not None and d in min_energy
                     and opt[1] > min_energy[d] + 1e-9})
    if differ:
        d0 = differ[0]
        opts = {g: optima[d0, g] for g in gammas if optima.get((d0, g))}
        ex = "; ".join(f"γ = {g:g}: {o[0]} steps, energy {o[1]:g}" for g, o in opts.items())
        out.append(f"**Min-energy optimal is not the agent's optimum for d ∈ {_set(differ)}.** There the oracle's "
                   f"γ-optimal path (value iteration on the same rewards) is shorter and costs more energy than the "
                   f"min-energy route (d = {d0}: the route is {d0} steps, energy {min_energy[d0]:g}; {ex}): the "
                   "discounted goal reward pays more for the steps saved than a hop or roll costs. A converged agent "
                   "is then γ-optimal and not min-energy optimal; the 'γ-optimal' column is the control's measure, "
                   "'min-energy optimal' is the paper's claim.")
    lost = [(g, sum(c.ever_reached for (_, gg), c in cells.items() if gg == g),
             sum(c.reached for (_, gg), c in cells.items() if gg == g),
             sum(c.n for (_, gg), c in cells.items() if gg == g)) for g in gammas]
    lost = [x for x in lost if x[1] - x[2] >= max(2, x[3] // 10)]
    if lost:
        out.append("**Found, then lost.** " + "; ".join(
            f"γ = {g:g}: a greedy evaluation during training reached the goal in {e}/{n} runs, the final greedy "
            f"path in {r}/{n}" for g, e, r, n in lost) + ".")
    return "\n\n".join(out)


FULL_SEEDS, FULL_FRAMES = 10, 200_000  # the grid issue 22 §1 asks for


def _fps(jobs: list[Job]) -> str:
    fps = [j.aggregate_fps for j in jobs if j.aggregate_fps]
    return f"{statistics.median(fps):,.0f}".replace(",", " ") if fps else "?"


def _hours(jobs: list[Job], frames: float) -> str:
    fps = [j.aggregate_fps for j in jobs if j.aggregate_fps]
    return f"about {frames / statistics.median(fps) / 3600:.1f} h" if fps else "hours"


def _commands(root: Path) -> list[dict]:
    f = root / "commands.json"
    return json.loads(f.read_text()) if f.exists() else []


def _budget_note(jobs: list[Job], seeds: list[int], frames: list[int]) -> str:
    """Say whether the grid is the issue's (10 seeds x 200 000 frames per cell) or a reduced one."""
    if len(seeds) >= FULL_SEEDS and frames and min(frames) >= FULL_FRAMES:
        per_run = f"{min(frames):,}".replace(",", " ")
        return (f"**The issue's full grid**: {len(seeds)} seeds × {per_run} frames per (d, γ) "
                f"({sum(j.frames for j in jobs) / 1e6:.1f} M frames), at {_fps(jobs)} aggregate frames/s "
                "in one vectorised process per γ.")
    return f"""**Reduced from the issue's grid.** The issue asks for 10 seeds × 200 000 frames per (d, γ)
(150 runs, 30 M frames); at the {_fps(jobs)} aggregate frames/s measured here in one vectorised
process that is {_hours(jobs, 30e6)} of training, more than this session had. This grid has
{len(seeds)} seeds × {", ".join(f"{f:,}".replace(",", " ") for f in frames)} frames
({sum(j.frames for j in jobs) / 1e6:.1f} M frames). The budget matters most at d = 55: the paper's
first successes came at 110 k–180 k frames and this repository's (200 k-frame protocol) at
35 k–87 k, so "not reached at d = 55" here is no evidence beyond the verdict's own 200 k and 1 M
runs; the short starts are where this control has power."""


def readme(cells: dict[tuple[int, float], Cell], jobs: list[Job], unfinished: list[Path], commands: list[dict],
           root_label: str, commit: str | None = None) -> str:
    starts = {j.d: j.start for j in jobs}
    optima = {(d, g): gamma_optimum(starts[d], g) for d, g in cells}
    seeds = sorted({j.seed for j in jobs})
    frames = sorted({j.frames for j in jobs})
    drivers = list(dict.fromkeys(c.get("driver", "python experiments/positive_control/run.py").strip()
                                 for c in commands))
    cmd_lines = "\n".join(c["command"] for c in commands) or "(no commands.json found)"
    walls = "\n".join(f"| {c['gamma']:g} | {c['wall_seconds']:.0f} | {c['rc']} | {c.get('finished_utc', '')} |"
                      for c in commands)
    total_wall = sum(c["wall_seconds"] for c in commands)
    commits = sorted({c["commit"] for c in commands if c.get("commit")} | ({commit} if commit else set()))
    engine = ", ".join(f"`{c}`" for c in commits) or "not recorded"
    unf = ("\n\nUnfinished jobs (no `summary.json`, not in the table): "
           + ", ".join(f"`{p.relative_to(p.parents[1])}`" for p in unfinished) + ".") if unfinished else ""
    return f"""# Positive control: does the paper's agent converge from short horizons? (issue 22 §1)

**Question.** The verdict ([`../VERDICT.md`](../VERDICT.md)) is that the paper's agent (Double DQN +
dueling head + prioritized replay, Table 2's settings) never converges to a greedy path that
reaches the goal on the 55-step terrain B route. Is that the implementation, or the horizon? Here
the same agent (`+exp=terrainB`, its defaults) starts on terrain B's min-energy route d steps
before the goal, d ∈ {{{", ".join(str(d) for d in sorted(starts))}}} (55: the original start), for
γ ∈ {{{", ".join(f"{g:g}" for g in sorted({g for _, g in cells}))}}}. If the implementation is
sound, the final greedy path (ε = 0) should reach the goal from the short starts, and be optimal
for the objective the agent is trained on, the γ-discounted return (which from d ≥ 10 is not the
min-energy route: see below).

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

Engine version (git commit of the code that trained these runs): {engine}.

{_budget_note(jobs, seeds, frames)}

## Results

{markdown_table(cells, starts, optima)}

![greedy path reaches the goal, against d](convergence.png)

`convergence.png`: the share of seeds whose final greedy path reaches the goal (left) and is
γ-optimal (right), against d, one line per γ (the points of different γ are drawn slightly apart
along d so that equal values stay visible).

Columns: *reached the goal at some evaluation*: any of the greedy evaluations made every 1 000
frames during training (`evals.csv`); *γ-optimal*: the final greedy path's discounted return is
within {DISCOUNTED_TOL:g} of the oracle's optimum (`summary.json` `gaps.discounted`); *min-energy
optimal*: its energy is the oracle's minimum (`summary.json` `optimal`); *behaviour success*: the
ε-greedy training episodes (ε ends at 0.1), so it is below 1 even for a converged agent on a long
route. From the short starts most first successes come in the first few hundred frames, while ε is
still about 1 (a random walk finds a goal 5 or 10 steps away; the same seed often gives the same
frame at every γ), so the first-success column measures learning only from the longer starts.

**What the table shows.**

{reading(cells, optima, {j.d: j.min_energy for j in jobs if j.min_energy is not None})}

The numbers behind it, by γ:

{statement(cells)}
"""


def build(root: Path, out: Path, root_label: str | None = None, commit: str | None = None
          ) -> dict[tuple[int, float], Cell]:
    jobs, unfinished = collect(root)
    if not jobs:
        raise SystemExit(f"error: no finished job (summary.json) under {root}")
    cells = table(jobs)
    out.mkdir(parents=True, exist_ok=True)
    figure(cells, out / "convergence.png")
    label = root_label or _label(root)
    (out / "README.md").write_text(readme(cells, jobs, unfinished, _commands(root), label, commit))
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
    p.add_argument("--commit", help="the engine's git commit, for sweeps whose commands.json does not record it")
    a = p.parse_args(argv)
    cells = build(Path(a.root), Path(a.out), commit=a.commit)
    print(markdown_table(cells, {}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
