"""The tables of ``experiments/peer/README.md``, written from the runs (never by hand).

Reads the SB3 peer's rows (``benchmarks/results/sb3_peer_full.jsonl``, ``sb3_peer_1m.jsonl``,
written by ``experiments/peer/run.sh``) and our paper agent's per-seed rows from
``experiments/discrete/README.md`` and ``experiments/terrainB/README.md`` ("Per run"), and
rewrites the block between the README's ``<!-- peer-table:start -->`` and ``<!-- peer-table:end -->``
markers. A seed that ``run.sh`` runs but whose row is not there yet is listed as running.

    python experiments/peer/table.py            # rewrite the README block
    python experiments/peer/table.py --check    # exit 1 if the README block is out of date
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "experiments" / "peer" / "README.md"
START, END = "<!-- peer-table:start -->", "<!-- peer-table:end -->"


@dataclass(frozen=True)
class Group:
    """One (map, budget) cell of the protocol and where its rows live."""

    terrain: str  # the peer's --terrain
    frames: int
    seeds: tuple[int, ...]
    jsonl: str  # under benchmarks/results
    ours_readme: str  # experiments/<dir>/README.md holding our agent's per-seed rows
    ours_condition: str  # the "condition" column of those rows


GROUPS = (
    Group("discrete", 200_000, (0, 1, 2, 3, 4), "sb3_peer_full.jsonl", "discrete", "the paper's agent"),
    Group("B", 200_000, (0, 1, 2, 3, 4), "sb3_peer_full.jsonl", "terrainB", "the paper's agent"),
    Group("B", 1_000_000, (0, 1), "sb3_peer_1m.jsonl", "terrainB",
          "the paper's agent, collector.total_frames=1000000"),
)


def load_rows(path: Path) -> list[dict[str, Any]]:
    """The JSON rows of ``path`` (none if it does not exist yet); a damaged line is an error."""
    if not path.is_file():
        return []
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise SystemExit(f"error: {path.name} line {n} is not JSON: {e}") from None
    return rows


def peer_rows(group: Group, rows: list[dict[str, Any]]) -> dict[int, dict[str, Any]]:
    """This group's finished seeds, by seed; a seed run twice is an error, not a silent pick."""
    out: dict[int, dict[str, Any]] = {}
    for r in rows:
        if (r.get("kind"), r.get("env"), r.get("terrain"), r.get("max_frames")) != (
            "budget", "independent", group.terrain, group.frames
        ) or r.get("perturb"):
            continue
        if r["seed"] in out:
            raise SystemExit(f"error: {group.jsonl} has seed {r['seed']} of {group.terrain} "
                             f"{group.frames} twice")
        out[r["seed"]] = r
    return out


def ours_rows(group: Group, root: Path = ROOT) -> list[list[str]]:
    """Our agent's per-seed cells (the README's "Per run" table) for ``group.ours_condition``."""
    text = (root / "experiments" / group.ours_readme / "README.md").read_text()
    cells = []
    for line in text.splitlines():
        parts = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(parts) == 12 and parts[0] == group.ours_condition and parts[1].isdigit():
            cells.append(parts)
    if not cells:
        raise SystemExit(f"error: no per-run rows of {group.ours_condition!r} in "
                         f"experiments/{group.ours_readme}/README.md")
    return cells


def ours_converged(group: Group, root: Path = ROOT) -> tuple[str, str]:
    """("k of n" greedy reaches, "k of n" min-energy optimal) from the README's "Converged?" table."""
    text = (root / "experiments" / group.ours_readme / "README.md").read_text()
    for line in text.splitlines():
        parts = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(parts) == 9 and parts[0] == group.ours_condition and " of " in parts[1]:
            return parts[1], parts[2]
    raise SystemExit(f"error: no 'Converged?' row of {group.ours_condition!r} in "
                     f"experiments/{group.ours_readme}/README.md")


def _frames(v: dict[str, Any] | None) -> str:
    return "—" if v is None else f"{v['frames']:,}"


def greedy_cell(r: dict[str, Any]) -> str:
    if r["final_outcome"] == "goal":
        return (f"reaches, energy {r['final_energy']:g}, {r['final_steps']} steps"
                + (" (optimal)" if r["final_optimal"] else ""))
    return f"{r['final_outcome']} after {r['final_steps']} steps"


def per_seed_table(groups: tuple[Group, ...], rows: dict[str, list[dict[str, Any]]]) -> list[str]:
    out = [
        "| map | frames | seed | final greedy path | min-energy optimal | energy gap "
        "| greedy evaluations reaching the target | first greedy path at the target (frames) "
        "| first optimal evaluation (frames) "
        "| behaviour: success, last 100 | behaviour: median steps | episodes "
        "| first training success (frames) | frames/s |",
        "|---|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for g in groups:
        done = peer_rows(g, rows[g.jsonl])
        for seed in g.seeds:
            r = done.get(seed)
            if r is None:
                out.append(f"| {g.terrain} | {g.frames:,} | {seed} | running |" + " |" * 10)
                continue
            gap = "—" if r["energy_gap"] is None else f"{r['energy_gap']:+.2f}"
            out.append(
                f"| {g.terrain} | {g.frames:,} | {seed} | {greedy_cell(r)} | {'yes' if r['final_optimal'] else 'no'} "
                f"| {gap} | {r['goal_evaluations']} of {r['evaluations']} | {_frames(r['first_goal_eval'])} "
                f"| {_frames(r['first_optimal_eval'])} "
                f"| {r['behaviour_success']:.2f} | {r['behaviour_median_steps']:g} | {r['episodes']:,} "
                f"| {_frames(r['first_train_goal'])} | {r['fps']:.0f} |"
            )
    return out


def _count(n: int, of: int) -> str:
    return f"{n} of {of}" if of else "—"


def summary_table(groups: tuple[Group, ...], rows: dict[str, list[dict[str, Any]]], root: Path = ROOT) -> list[str]:
    out = [
        "| map | frames | agent | seeds finished | final greedy path reaches the target | min-energy optimal "
        "| behaviour: success, last 100, per seed | first training success (seeds; median frames) "
        "| our rows from |",
        "|---|---:|---|---|---|---|---|---|---|",
    ]
    for g in groups:
        done = [r for _, r in sorted(peer_rows(g, rows[g.jsonl]).items())]
        n = len(done)
        running = len(g.seeds) - n
        firsts = [r["first_train_goal"]["frames"] for r in done if r["first_train_goal"] is not None]
        med = f"; {statistics.median(firsts):,.0f}" if firsts else ""
        behaviour = ", ".join(f"{r['behaviour_success']:.2f}" for r in done)
        out.append(
            f"| {g.terrain} | {g.frames:,} | SB3 DQN, independent env | {n} of {len(g.seeds)}"
            + (f" ({running} running)" if running else "")
            + f" | {_count(sum(r['final_outcome'] == 'goal' for r in done), n)}"
            f" | {_count(sum(r['final_optimal'] for r in done), n)}"
            f" | {behaviour or '—'}"
            f" | {_count(len(firsts), n)}{med} | — |"
        )
        ours = ours_rows(g, root)
        reaches, optimal = ours_converged(g, root)
        # The per-run rows must tell the same story as the summary they come with.
        assert reaches == _count(sum(c[7].startswith("reaches") for c in ours), len(ours)), (g, reaches)
        firsts_ours = [int(c[5].split("/")[0].replace(",", "")) for c in ours if c[5] != "—"]
        med_ours = f"; {statistics.median(firsts_ours):,.0f}" if firsts_ours else ""
        out.append(
            f"| {g.terrain} | {g.frames:,} | our paper agent (Double + Dueling + PER) | {len(ours)} of {len(ours)}"
            f" | {reaches} | {optimal}"
            f" | {', '.join(c[10] for c in ours)} | {len(firsts_ours)} of {len(ours)}{med_ours}"
            f" | `experiments/{g.ours_readme}/README.md` (\"{g.ours_condition}\") |"
        )
    return out


def block(root: Path = ROOT) -> str:
    res = root / "benchmarks" / "results"
    rows = {g.jsonl: load_rows(res / g.jsonl) for g in GROUPS}
    lines = ["### Summary", "", *summary_table(GROUPS, rows, root), "", "### Per seed (SB3 peer)", "",
             *per_seed_table(GROUPS, rows)]
    return "\n".join([START, *lines, END])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--check", action="store_true", help="exit 1 if the README block is out of date")
    args = p.parse_args(argv)
    text = README.read_text()
    if text.count(START) != 1 or text.count(END) != 1:
        print(f"error: {README.name} needs exactly one {START} ... {END} block", file=sys.stderr)
        return 2
    head, rest = text.split(START)
    _, tail = rest.split(END)
    new = head + block() + tail
    if args.check:
        if new != text:
            print("error: experiments/peer/README.md is out of date: run experiments/peer/table.py",
                  file=sys.stderr)
            return 1
        return 0
    README.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
