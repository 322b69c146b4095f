"""Table 3 (training indicators) as Markdown and JSON: mean ± spread over seeds, beside the paper.

Indicators, per run (``summary.json``):
1. ``first_success.frames``  -- frames until the first training episode that reached the goal;
2. ``first_success.seconds`` -- wall seconds until then;
3. ``converged_episode``     -- the episode from which the greedy path stayed the same, reaching
   the goal, to the end of training.
A run where an indicator is null (never reached / never converged) is counted, never filled in:
the cell says how many seeds reached it, and the mean is over those seeds only.

Beside them, the final greedy path's two gaps to the oracle (``summary["gaps"]``): the energy gap
(energy above the min-energy path, the path the paper calls optimal; seeds whose path reaches the
goal) and the discounted gap (the oracle's optimal γ-discounted return minus the greedy episode's,
the objective the agent optimises). The paper's figures show neither gap: they plot steps per
episode and accumulated Qtarget, and call the min-energy path the optimum.
"""

from __future__ import annotations

import math
import statistics
from typing import Any

from analysis.load import Collection, Run
from hopper_rl.evaluate import run_gaps
from hopper_rl.train.report import PAPER_TABLE3

# Jiang et al. 2020, Table 3 (terrain B perturbed; one run each): one copy, in the package.

INDICATORS = [("frames", "1: frames to first success"), ("seconds", "2: seconds to first success"),
              ("episode", "3: converged episode")]


def indicator(run: Run, name: str) -> float | None:
    s = run.summary
    if name == "episode":
        v = s.get("converged_episode")
    else:
        v = (s.get("first_success") or {}).get(name)
    return None if v is None else float(v)


def perturb_percent(run: Run) -> float:
    return float(((run.config.get("terrain") or {}).get("perturb") or {}).get("percent", 0) or 0)


def stats(values: list[float | None]) -> dict[str, Any]:
    """Mean and spread (sample standard deviation; 0 for one value) over the non-null values."""
    present = [v for v in values if v is not None]
    out: dict[str, Any] = {"values": values, "n": len(values), "reached": len(present)}
    if present:
        out["mean"] = statistics.fmean(present)
        out["sd"] = statistics.stdev(present) if len(present) > 1 else 0.0
        out["min"], out["max"] = min(present), max(present)
    return out


def fmt_number(v: float, name: str) -> str:
    return f"{v:.1f}" if name == "seconds" else f"{v:.0f}"


def fmt_stats(st: dict[str, Any], name: str) -> str:
    """``mean ± sd`` (``n`` seeds), or ``not reached (k of n seeds)`` when some or all are null."""
    n, k = st["n"], st["reached"]
    if k == 0:
        return f"not reached (0 of {n} seed{'s' if n != 1 else ''})"
    text = fmt_number(st["mean"], name)
    if k > 1:
        text += f" ± {fmt_number(st['sd'], name)}"
    if k < n:
        text += f" (reached {k} of {n} seeds; mean over those)"
    elif n > 1:
        text += f" (n={n})"
    return text


def fmt_gap(st: dict[str, Any]) -> str:
    """``mean ± sd`` of a gap to the oracle (3 decimals), with how many seeds have one."""
    if st["reached"] == 0:
        return "—"
    text = f"{st['mean']:.3f}" + (f" ± {st['sd']:.3f}" if st["reached"] > 1 else "")
    return text + (f" ({st['reached']} of {st['n']})" if st["reached"] < st["n"] else "")


def group_rows(col: Collection) -> list[dict[str, Any]]:
    """One row per condition with every indicator's per-seed values and statistics."""
    rows = []
    for condition, runs in col.groups().items():
        first = runs[0]
        pct = perturb_percent(first)
        row: dict[str, Any] = {
            "condition": condition, "terrain": first.summary.get("terrain"), "agent": first.summary.get("agent"),
            "replay": first.summary.get("replay"), "perturb_percent": pct,
            "seeds": [r.seed for r in runs], "jobs": [r.job for r in runs],
            "frames_run": stats([float(r.summary["frames"]) for r in runs]),
            "wall_seconds": stats([float(r.summary["wall_seconds"]) for r in runs]),
            "greedy_reached": sum(bool(r.summary["greedy"]["reached"]) for r in runs),
            "optimal": sum(bool(r.summary.get("optimal")) for r in runs),
            "final_energy_gap": stats([_final_gap(r) for r in runs]),
            "final_discounted_gap": stats([run_gaps(r.path, r.summary)["discounted"] for r in runs]),
        }
        row["indicators"] = {name: stats([indicator(r, name) for r in runs]) for name, _ in INDICATORS}
        paper = PAPER_TABLE3.get(int(pct)) if pct == int(pct) and str(first.summary.get("terrain", "")).startswith(
            "B") else None
        row["paper"] = paper
        rows.append(row)
    return rows


def _final_gap(run: Run) -> float | None:
    g = run.summary["greedy"]
    if not g.get("reached") or g.get("energy") is None:
        return None
    return float(g["energy"]) - float(run.summary["oracle"]["min_energy"])


def markdown(rows: list[dict[str, Any]]) -> str:
    """Table 3 as Markdown: our value, then the paper's, for each indicator; then the outcome."""
    head = ["condition", "seeds"]
    for _, label in INDICATORS:
        head += [label, "paper"]
    head += ["greedy path reaches goal", "min-energy optimal", "energy gap (reached)", "discounted gap",
             "frames run", "wall s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [row["condition"], ",".join(str(s) for s in row["seeds"])]
        for name, _ in INDICATORS:
            cells.append(fmt_stats(row["indicators"][name], name))
            cells.append(fmt_number(row["paper"][name], name) if row["paper"] else "—")
        n = len(row["seeds"])
        cells += [f"{row['greedy_reached']} of {n}", f"{row['optimal']} of {n}",
                  fmt_gap(row["final_energy_gap"]), fmt_gap(row["final_discounted_gap"]),
                  fmt_stats(row["frames_run"], "frames"), fmt_stats(row["wall_seconds"], "seconds")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def json_ready(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows with NaN/inf replaced by None, for ``json.dumps``."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        return v

    return [clean(r) for r in rows]
