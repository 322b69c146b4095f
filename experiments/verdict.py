"""VERDICT.md's numbers, computed from the results tables in the repository (issue 22 §5).

    python experiments/verdict.py [--check]

Reads only committed tables: every experiment's ``results/runs.json`` (every run's summary and its
behaviour reading, written by ``experiments/build.py``), ``agents/analysis/table3.json`` (agent ×
replay), ``protocol/long_budget*/table3.json`` and ``protocol/long_budget.md``'s per-seed tables
(1 000 000 frames), ``protocol/screening.md`` and ``protocol/preset_paper_10seeds.md`` (the
screening, whose run directories are not kept) and ``perturbation/draws.csv``. Writes
``protocol/statistics.md`` and ``protocol/statistics.json`` (every number VERDICT.md quotes, with the
per-seed values behind it), the blocks of ``VERDICT.md`` between its ``verdict.py`` markers, and the
summary rows of ``protocol/long_budget.md``. ``--check`` writes nothing and exits 1 when a file
differs from what the tables give (a number edited by hand).

Statistics, chosen for censored, few-seed data:
- first success is a time to event: a run without one is *censored* at its budget, not dropped, so
  its central value is the Kaplan-Meier median over all seeds (``lifelines``) with its 95 % CI
  (Brookmeyer-Crowley, through the log(-log) band lifelines computes); a mean over the seeds that
  succeeded would leave out exactly the slow seeds;
- rates over seeds (first success, behaviour success, greedy reached) carry 95 % stratified
  bootstrap CIs as ``rliable`` computes them (Agarwal et al., NeurIPS 2021: runs resampled within
  each experiment), not mean ± sd;
- bimodal per-seed readings are reported as their split (how many seeds in each band), not a mean;
- two conditions are compared by two-sided p-values (Fisher on counts, Mann-Whitney on per-seed
  values: ``analysis.stats``; log-rank on censored first-success frames: ``lifelines``), and a
  difference not detected is "no detectable effect", not a refutation.

Needs the ``stats`` extra (``make setup-stats``); ``make verdict`` installs it and runs this.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
EXP = ROOT / "experiments"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from analysis.stats import fisher_exact_p, mann_whitney_p  # noqa: E402
from hopper_rl.config import PAPER_EXPERIMENTS  # noqa: E402

try:
    from lifelines import KaplanMeierFitter
    from lifelines.statistics import logrank_test
    from lifelines.utils import median_survival_times
    from rliable import library as rly
    from rliable import metrics as rlm
except ImportError as exc:  # one line, never a traceback: the extra is not part of the main job
    raise SystemExit(f"error: experiments/verdict.py needs the stats extra ({exc.name} missing): "
                     "make setup-stats, or pip install -e '.[stats]'") from None

PROTOCOL = list(PAPER_EXPERIMENTS)
PERTURBED = PROTOCOL[3:]
PAPER_WINDOW = (109_978, 180_504)  # Table 3: the paper's first successes on B + 1-4 % (one run each)
PAPER_EPISODES = (4_296, 7_665)  # Table 3: the paper's converged episodes
# The paper's Table 2, as printed (its eight rows; nothing else in the agent is in a table of the paper)
PAPER_TABLE2 = {"minibatch size": "32", "replay memory size": "20000", "discount factor": "0.9",
                "learning rate": "0.0025", "initial exploration": "1", "final exploration": "0.1",
                "epsilon increment": "0.00025", "replace target iteration": "300"}
BOOT_REPS = 20_000
BOOT_SEED = 2021  # fixed: the CIs are part of a tested text, so the resampling must repeat exactly
HIGH, LOW = 0.8, 0.2  # behaviour bands: a seed that mostly reaches the target / one that rarely does

BEGIN = "<!-- verdict.py: {name}, begin -->"
END = "<!-- verdict.py: {name}, end -->"
VERDICT = EXP / "VERDICT.md"
LONG_BUDGET = EXP / "protocol" / "long_budget.md"
STATS_MD = EXP / "protocol" / "statistics.md"
STATS_JSON = EXP / "protocol" / "statistics.json"


# ---------------------------------------------------------------- formatting

def num(v: float, digits: int = 0) -> str:
    """``35,629`` / ``0.56``: thousands separated by commas, as every results table here writes them."""
    return f"{v:,.{digits}f}"


def frames_text(v: float) -> str:
    return "not reached" if math.isinf(v) else num(v)


def ci_text(lo: float, hi: float, digits: int = 0) -> str:
    return f"[{num(lo, digits) if math.isfinite(lo) else '—'}, {num(hi, digits) if math.isfinite(hi) else '∞'}]"


def p_text(p: float) -> str:
    return "< 0.001" if p < 0.0005 else f"{p:.3f}"


def p_eq(p: float) -> str:
    """``p = 0.013`` / ``p < 0.001``: a p-value in a sentence."""
    return "p < 0.001" if p < 0.0005 else f"p = {p:.3f}"


# ---------------------------------------------------------------- reading the tables

def md_rows(text: str, first_cell: str | None = None) -> list[list[str]]:
    """The body rows of every Markdown table in ``text`` (cells stripped), optionally only those
    whose first cell is ``first_cell``."""
    def rule(line: str) -> bool:
        return line.startswith("|") and set(line.replace("|", "").strip()) <= set("-: ")

    lines = text.splitlines()
    rows = []
    for i, line in enumerate(lines):
        if not line.startswith("|") or rule(line) or (i + 1 < len(lines) and rule(lines[i + 1])):
            continue  # not a table line, a rule, or a header (the line above a rule)
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if first_cell is None or cells[0] == first_cell:
            rows.append(cells)
    return rows


def _int(cell: str) -> int:
    return int(cell.replace(",", "").replace(" ", ""))


def _kn(cell: str) -> tuple[int, int]:
    """``8/10`` -> (8, 10)."""
    m = re.match(r"(\d+)/(\d+)", cell)
    if not m:
        raise SystemExit(f"error: expected a count k/n in a results table, found {cell!r}")
    return int(m.group(1)), int(m.group(2))


def runs_of(exp: str, frames: int, root: Path = EXP) -> list[dict[str, Any]]:
    """The paper's agent's runs of one experiment at one budget, by seed (``results/runs.json``)."""
    path = root / exp / "results" / "runs.json"
    if not path.is_file():
        raise SystemExit(f"error: {path.relative_to(root.parent)} missing: run experiments/build.py first")
    runs = [r for r in json.loads(path.read_text())
            if (r["agent"], r["replay"]) == ("double_dueling", "prioritized") and r["frames"] == frames]
    if not runs:
        raise SystemExit(f"error: {exp}: no run of the paper's agent with {frames:,} frames in {path.name}")
    if any("behaviour" not in r for r in runs):
        raise SystemExit(f"error: {path}: runs without the behaviour reading; rebuild with experiments/build.py")
    # Both gaps from the experiment's Table 3 rows: runs written before summaries carried them have
    # them recomputed from their checkpoints there (analysis.table), not in their summaries
    rows = [r for r in table3_rows(root / exp / "results" / "table3.json")
            if (r["agent"], r["replay"]) == ("double_dueling", "prioritized")
            and set(r["frames_run"]["values"]) == {float(frames)}]
    if len(rows) != 1:
        raise SystemExit(f"error: {exp}: {len(rows)} Table 3 rows of the paper's agent at {frames:,} frames, not one")
    gaps = {s: (e, d) for s, e, d in zip(rows[0]["seeds"], rows[0]["final_energy_gap"]["values"],
                                          rows[0]["final_discounted_gap"]["values"], strict=True)}
    for r in runs:
        r["table_gaps"] = {"energy": gaps[r["seed"]][0], "discounted": gaps[r["seed"]][1]}
    return sorted(runs, key=lambda r: r["seed"])


def first_frames(run: dict[str, Any]) -> float | None:
    fs = run.get("first_success")
    return None if fs is None else float(fs["frames"])


def table3_rows(path: Path) -> list[dict[str, Any]]:
    return json.loads(path.read_text())["rows"]


# ---------------------------------------------------------------- statistics

def km(first: list[float | None], budgets: list[float]) -> dict[str, Any]:
    """Kaplan-Meier over all seeds of first-success frames, a run without one censored at its
    budget: the median (inf: more than half the seeds never succeeded) and its 95 % CI."""
    durations = [b if f is None else f for f, b in zip(first, budgets, strict=True)]
    events = [f is not None for f in first]
    fit = KaplanMeierFitter().fit(durations, event_observed=events)
    ci = median_survival_times(fit.confidence_interval_)
    return {"median": float(fit.median_survival_time_), "lo": float(ci.iloc[0, 0]), "hi": float(ci.iloc[0, 1]),
            "events": int(sum(events)), "n": len(events), "budget": max(budgets)}


def km_text(k: dict[str, Any]) -> str:
    if math.isinf(k["median"]):
        return f"not reached (> {num(k['budget'])}; CI lower bound {frames_text(k['lo'])})"
    return f"{num(k['median'])} {ci_text(k['lo'], k['hi'])}"


def against_window(k: dict[str, Any]) -> str:
    """A KM median against the paper's window, its CI included: ``comparable or later`` when the
    median lies after the window but its CI reaches into it."""
    lo, hi = PAPER_WINDOW
    if lo <= k["median"] <= hi:
        return "comparable"
    if k["median"] > hi:
        return "comparable or later" if k["lo"] <= hi else "later"
    return "comparable or sooner" if k["hi"] >= lo else "sooner"


def logrank_p(a: tuple[list[float | None], list[float]], b: tuple[list[float | None], list[float]]) -> float:
    """Two-sided log-rank p-value that two sets of censored first-success frames share one curve."""
    def prep(first: list[float | None], budgets: list[float]) -> tuple[list[float], list[bool]]:
        return [bb if f is None else f for f, bb in zip(first, budgets, strict=True)], [f is not None for f in first]
    (da, ea), (db, eb) = prep(*a), prep(*b)
    return float(logrank_test(da, db, event_observed_A=ea, event_observed_B=eb).p_value)


def bootstrap_mean(scores: np.ndarray) -> dict[str, float]:
    """Mean over runs and its 95 % stratified bootstrap CI (rliable): ``scores`` is runs × tasks
    (seeds × experiments); runs are resampled within each task."""
    # rliable 1.2.0 draws its resamples from numpy's global generator (StratifiedBootstrap.update_indices
    # ignores random_state), so that generator is seeded, before each estimate, for repeatable CIs
    np.random.seed(BOOT_SEED)
    point, interval = rly.get_interval_estimates(
        {"x": np.asarray(scores, dtype=float)}, lambda s: np.array([rlm.aggregate_mean(s)]), reps=BOOT_REPS)
    return {"mean": float(point["x"][0]), "lo": float(interval["x"][0][0]), "hi": float(interval["x"][1][0])}


def boot_text(b: dict[str, float]) -> str:
    return f"{b['mean']:.2f} {ci_text(b['lo'], b['hi'], 2)}"


def split(values: list[float]) -> dict[str, Any]:
    """Per-seed values cut into bands (≥ HIGH, < LOW, between), each with its count and range."""
    bands = {"high": [v for v in values if v >= HIGH], "low": [v for v in values if v < LOW],
             "middle": [v for v in values if LOW <= v < HIGH]}
    return {k: {"n": len(v), "min": min(v) if v else None, "max": max(v) if v else None} for k, v in bands.items()}


def split_text(values: list[float]) -> str:
    s = split(values)
    parts = []
    for key in ("high", "middle", "low"):
        b = s[key]
        if b["n"]:
            rng = f"{b['min']:.2f}" if b["min"] == b["max"] else f"{b['min']:.2f}–{b['max']:.2f}"
            parts.append(f"{b['n']} at {rng}")
    return f"{', '.join(parts)} (of {len(values)})"


def window_counts(first: list[float | None]) -> dict[str, int]:
    got = [f for f in first if f is not None]
    lo, hi = PAPER_WINDOW
    return {"before": sum(f < lo for f in got), "within": sum(lo <= f <= hi for f in got),
            "after": sum(f > hi for f in got), "never": sum(f is None for f in first)}


# ---------------------------------------------------------------- the numbers

def experiment_numbers(exp: str, frames: int, root: Path) -> dict[str, Any]:
    runs = runs_of(exp, frames, root)
    first = [first_frames(r) for r in runs]
    budgets = [float(r["frames"]) for r in runs]
    beh = [r["behaviour"]["success_last"] for r in runs]
    if any(b is None for b in beh):
        raise SystemExit(f"error: {exp}: a run without a behaviour reading (no episodes)")
    eg = [r["table_gaps"]["energy"] for r in runs if r["table_gaps"]["energy"] is not None]
    return {
        "experiment": exp, "frames": frames, "n": len(runs), "seeds": [r["seed"] for r in runs],
        "first_success": first, "first_success_count": sum(f is not None for f in first),
        "km": km(first, budgets), "window": window_counts(first),
        "first_success_rate": bootstrap_mean(np.array([[f is not None] for f in first])),
        "behaviour_success": beh, "behaviour_split": split(beh),
        "behaviour_rate": bootstrap_mean(np.array([[b] for b in beh])),
        "behaviour_median_steps": [r["behaviour"]["median_steps_last"] for r in runs],
        "greedy_reached": sum(bool(r["greedy"]["reached"]) for r in runs),
        "optimal": sum(bool(r["optimal"]) for r in runs),
        "converged": sum(r["converged_episode"] is not None for r in runs),
        "episodes": [r["episodes"] for r in runs],
        "energy_gap": eg,
        "discounted_gap_mean": float(np.mean([r["table_gaps"]["discounted"] for r in runs])),
        "discounted_optimum": float(runs[0]["oracle"]["discounted_optimum"]),
        "min_energy_steps": int(runs[0]["oracle"]["min_energy_steps"]),
    }


def factor_numbers(root: Path) -> list[dict[str, Any]]:
    """Agent × replay on B (agents/): each of PER, Double DQN and the dueling head with it against
    without it, 40 runs a side: first success counts (Fisher) and censored frames (log-rank)."""
    rows = {r["condition"]: r for r in table3_rows(root / "agents" / "analysis" / "table3.json")}
    factors = {"PER": lambda a, r: r == "prioritized", "Double DQN": lambda a, r: a.startswith("double"),
               "dueling head": lambda a, r: "dueling" in a}
    out = []
    for name, has in factors.items():
        sides: dict[bool, tuple[list[float | None], list[float]]] = {True: ([], []), False: ([], [])}
        for cond, row in rows.items():
            agent, replay = cond.split("/")
            side = sides[has(agent, replay)]
            side[0].extend(row["indicators"]["frames"]["values"])
            side[1].extend(row["frames_run"]["values"])
        with_, without = sides[True], sides[False]
        k1, n1 = sum(v is not None for v in with_[0]), len(with_[0])
        k2, n2 = sum(v is not None for v in without[0]), len(without[0])
        out.append({"factor": name, "with": [k1, n1], "without": [k2, n2], "fisher_p": fisher_exact_p(k1, n1, k2, n2),
                    "logrank_p": logrank_p(with_, without), "km_with": km(*with_), "km_without": km(*without),
                    "greedy_reached": sum(r["greedy_reached"] for r in rows.values()),
                    "runs": sum(len(r["seeds"]) for r in rows.values())})
    return out


def long_budget_numbers(root: Path) -> dict[str, Any]:
    """B at 1 000 000 frames: defaults (terrainB/results/runs.json) against the ``paper`` preset
    (protocol/long_budget_preset/table3.json and long_budget.md's per-seed table)."""
    d = experiment_numbers("terrainB", 1_000_000, root)
    prow = table3_rows(root / "protocol" / "long_budget_preset" / "table3.json")[0]
    text = (root / "protocol" / "long_budget.md").read_text()
    per_seed = {int(c[0]): c for c in md_rows(text.split("## The `paper` preset", 1)[1]) if c[0].isdigit()}
    seeds = prow["seeds"]
    if sorted(per_seed) != sorted(seeds):
        raise SystemExit("error: protocol/long_budget.md's preset table and long_budget_preset/table3.json "
                         "hold different seeds")
    p_first = prow["indicators"]["frames"]["values"]
    p_budget = prow["frames_run"]["values"]
    p_eps = [_int(per_seed[s][3]) for s in seeds]
    p_beh = [_int(per_seed[s][4]) / 100 for s in seeds]  # "successes in the last 100"
    p = {"n": len(seeds), "first_success": p_first, "first_success_count": sum(v is not None for v in p_first),
         "km": km(p_first, p_budget), "window": window_counts(p_first), "episodes": p_eps,
         "behaviour_success": p_beh, "greedy_reached": prow["greedy_reached"], "optimal": prow["optimal"],
         "converged": prow["indicators"]["episode"]["reached"],
         "discounted_gap_mean": prow["final_discounted_gap"]["mean"]}
    d_first, d_budget = d["first_success"], [1_000_000.0] * d["n"]
    tests = {"first_success_fisher": fisher_exact_p(p["first_success_count"], p["n"], d["first_success_count"], d["n"]),
             "first_success_logrank": logrank_p((p_first, p_budget), (d_first, d_budget)),
             "episodes_mann_whitney": mann_whitney_p(p_eps, d["episodes"]),
             "behaviour_mann_whitney": mann_whitney_p(p_beh, d["behaviour_success"]),
             "greedy_fisher": fisher_exact_p(p["greedy_reached"], p["n"], d["greedy_reached"], d["n"])}
    return {"defaults": d, "preset": p, "tests": tests}


def screening_numbers(root: Path) -> dict[str, Any]:
    """The screening (3 seeds per reading) and the preset's 10 seeds, as counts; the run directories
    are not kept, so only the tables' counts and means can be read."""
    rows = md_rows((root / "protocol" / "screening.md").read_text())
    readings = []
    for c in rows:
        if c[0].startswith("paper ("):
            continue
        readings.append({"reading": c[0], "seeds": _int(c[1]), "first": _kn(c[2]), "frames": c[3],
                         "window": _kn(c[4]), "episodes": c[6], "greedy": _kn(c[7]), "optimal": _kn(c[8])})
    base = next(r for r in readings if r["reading"] == "baseline")
    others = [r for r in readings if r["reading"] != "baseline"]
    pre = {c[0]: c for c in md_rows((root / "protocol" / "preset_paper_10seeds.md").read_text())}
    preset, defaults = pre["off_map_hazard"], pre["baseline"]
    pk, pn = _kn(preset[2])
    dk, dn = _kn(defaults[2])
    pw, dw = _kn(preset[4])[0], _kn(defaults[4])[0]
    n3 = base["seeds"]
    return {
        "readings": readings, "baseline": base,
        "screened": len(others), "runs": sum(r["seeds"] for r in others),
        "first": sum(r["first"][0] for r in others), "window": sum(r["window"][0] for r in others),
        "greedy": sum(r["greedy"][0] for r in others),
        "smallest_p": fisher_exact_p(n3, n3, 0, n3),  # 3 of 3 against 0 of 3: the strongest result 3 seeds allow
        "preset": {"first": [pk, pn], "window": [pw, pn], "greedy": _kn(preset[7]), "frames": preset[3],
                   "episodes": preset[6]},
        "defaults": {"first": [dk, dn], "window": [dw, dn], "greedy": _kn(defaults[7]), "frames": defaults[3],
                     "episodes": defaults[6]},
        "preset_tests": {"first_success_fisher": fisher_exact_p(pk, pn, dk, dn),
                         "window_fisher": fisher_exact_p(pw, pn, dw, dn)},
    }


def pretraining_numbers(root: Path) -> dict[str, Any]:
    """Fine-tuned from B against trained from scratch on B + 1-4 % (pretraining/README.md's tables:
    first success k/10 per map), at 200,000 frames and released at ε = 0.1 (50,000 frames)."""
    rows = md_rows((root / "pretraining" / "README.md").read_text())
    out: dict[str, Any] = {}
    for name, tuned in (("full", "fine-tuned from B"), ("eps01", "fine-tuned, ε 0.1")):
        scratch = [_kn(c[2]) for c in rows if len(c) > 2 and c[1] == "from scratch"
                   and len(c) == (10 if name == "full" else 6)]  # the two tables differ in width
        ft = [_kn(c[2]) for c in rows if len(c) > 2 and c[1] == tuned]
        if len(scratch) != 4 or len(ft) != 4:
            raise SystemExit(f"error: pretraining/README.md: expected 4 maps a side in the {tuned!r} table, "
                             f"found {len(scratch)} and {len(ft)}")
        k1, n1 = sum(k for k, _ in ft), sum(n for _, n in ft)
        k2, n2 = sum(k for k, _ in scratch), sum(n for _, n in scratch)
        out[name] = {"fine_tuned": [k1, n1], "scratch": [k2, n2], "fisher_p": fisher_exact_p(k1, n1, k2, n2)}
    return out


def draws_numbers(root: Path) -> dict[str, Any]:
    with (root / "perturbation" / "draws.csv").open() as f:
        rows = list(csv.DictReader(f))
    out: dict[str, Any] = {"levels": {}}
    for pct in (1, 2, 3, 4):
        mine = [r for r in rows if int(r["percent"]) == pct and r["exp_draw"] == "False"]
        ours = next(r for r in rows if int(r["percent"]) == pct and r["exp_draw"] == "True")
        out["levels"][pct] = {"draws": len(mine), "route_optimal": sum(r["old_route_optimal"] == "True" for r in mine),
                              "seed2020_energy": float(ours["energy"]),
                              "seed2020_changed": ours["energy_changed"] == "True"}
    return out


def numbers(root: Path = EXP) -> dict[str, Any]:
    """Everything VERDICT.md quotes, from the tables under ``root`` (the experiments folder)."""
    exps = {e: experiment_numbers(e, 200_000, root) for e in PROTOCOL}
    pooled = np.array([[f is not None for f in exps[e]["first_success"]] for e in PROTOCOL]).T
    behaviour = np.array([exps[e]["behaviour_success"] for e in PROTOCOL]).T
    greedy = np.array([[r["greedy"]["reached"] for r in runs_of(e, 200_000, root)] for e in PROTOCOL]).T
    perturbed_first = [f for e in PERTURBED for f in exps[e]["first_success"]]
    return {
        "experiments": exps,
        "discrete_paper": experiment_numbers("discrete_paper", 200_000, root),
        "protocol": {  # 7 experiments × 10 seeds: rliable's stratified bootstrap over seeds within experiments
            "runs": int(pooled.size), "first_success": int(pooled.sum()),
            "first_success_rate": bootstrap_mean(pooled), "behaviour_rate": bootstrap_mean(behaviour),
            "greedy_rate": bootstrap_mean(greedy.astype(float)), "greedy_reached": int(greedy.sum()),
            "optimal": sum(exps[e]["optimal"] for e in PROTOCOL),
            "perturbed_runs": len(perturbed_first),
            "perturbed_first": sum(f is not None for f in perturbed_first),
            "perturbed_km": km(perturbed_first, [200_000.0] * len(perturbed_first)),
            "perturbed_window": window_counts(perturbed_first),
        },
        "factors": factor_numbers(root),
        "long_budget": long_budget_numbers(root),
        "screening": screening_numbers(root),
        "draws": draws_numbers(root),
        "pretraining": pretraining_numbers(root),
    }


# ---------------------------------------------------------------- the texts

def _range(values: list[float], digits: int = 0) -> str:
    lo, hi = min(values), max(values)
    return num(lo, digits) if lo == hi else f"{num(lo, digits)}–{num(hi, digits)}"


def statistics_md(N: dict[str, Any]) -> str:
    """protocol/statistics.md: the tables every VERDICT number is read from."""
    ex, pr = N["experiments"], N["protocol"]
    lo, hi = PAPER_WINDOW
    out = ["# VERDICT.md's statistics", "",
           "Written by `python experiments/verdict.py` (the `stats` extra: `lifelines`, `rliable`) from the "
           "results tables in the repository: every experiment's `results/runs.json`, "
           "[`agents/analysis/table3.json`](../agents/analysis/table3.json), "
           "[`long_budget/`](long_budget/table3.json), [`long_budget_preset/`](long_budget_preset/table3.json) and "
           "[`long_budget.md`](long_budget.md), [`screening.md`](screening.md), "
           "[`preset_paper_10seeds.md`](preset_paper_10seeds.md), "
           "[`../perturbation/draws.csv`](../perturbation/draws.csv). Every value below with its per-seed data: "
           "[`statistics.json`](statistics.json).", "",
           "First success: Kaplan-Meier median of the frames to the first successful training episode over **all** "
           "seeds, a run without one censored at its budget (`lifelines`; 95 % CI of the median); \"not reached\": "
           "fewer than half the seeds succeeded within the budget. Rates: mean over seeds with its 95 % stratified "
           f"bootstrap CI (`rliable`, {BOOT_REPS:,} resamples, seed {BOOT_SEED}; Agarwal et al., NeurIPS 2021). "
           f"The paper's first successes (Table 3, B + 1–4 %, one run each): {num(lo)}–{num(hi)} frames.", "",
           "## The protocol (the paper's agent, 10 seeds × 200,000 frames)", "",
           "| experiment | first success | KM median frames [95 % CI] | rate [95 % CI] | before / within / after the "
           "paper's window, never | behaviour success, last 100: split | behaviour rate [95 % CI] | greedy reaches "
           "target | min-energy optimal | episodes | discounted gap (mean) | discounted optimum |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in [*PROTOCOL, "discrete_paper"]:
        x = ex[e] if e in ex else N["discrete_paper"]
        w = x["window"]
        out.append(f"| {e} | {x['first_success_count']}/{x['n']} | {km_text(x['km'])} | "
                   f"{boot_text(x['first_success_rate'])} | {w['before']} / {w['within']} / {w['after']}, "
                   f"{w['never']} | {split_text(x['behaviour_success'])} | {boot_text(x['behaviour_rate'])} | "
                   f"{x['greedy_reached']}/{x['n']} | {x['optimal']}/{x['n']} | {_range(x['episodes'])} | "
                   f"{x['discounted_gap_mean']:.3f} | {x['discounted_optimum']:.3f} |")
    pw = pr["perturbed_window"]
    out += ["", f"All 7 experiments ({pr['runs']} runs; stratified bootstrap over seeds within experiments): first "
            f"success in {pr['first_success']} of {pr['runs']}, rate {boot_text(pr['first_success_rate'])}; behaviour "
            f"success rate {boot_text(pr['behaviour_rate'])}; greedy path reaches the target in {pr['greedy_reached']} "
            f"of {pr['runs']}, rate {boot_text(pr['greedy_rate'])}; min-energy optimal in {pr['optimal']}.", "",
            f"B + 1–4 % pooled ({pr['perturbed_runs']} runs, the maps of Table 3): first success in "
            f"{pr['perturbed_first']} of {pr['perturbed_runs']}; KM median {km_text(pr['perturbed_km'])}; "
            f"{pw['before']} before the paper's window, {pw['within']} within, {pw['after']} after, "
            f"{pw['never']} never within 200,000 frames.", "",
            "## Agent × replay on B (10 seeds × 200,000 frames each, [`agents/`](../agents/README.md))", "",
            "| factor | first success with | without | Fisher p | KM median with | KM median without | log-rank p |",
            "|---|---|---|---|---|---|---|"]
    for f in N["factors"]:
        out.append(f"| {f['factor']} | {f['with'][0]}/{f['with'][1]} | {f['without'][0]}/{f['without'][1]} | "
                   f"{p_text(f['fisher_p'])} | {km_text(f['km_with'])} | {km_text(f['km_without'])} | "
                   f"{p_text(f['logrank_p'])} |")
    out += ["", f"Greedy path reaches the target in {N['factors'][0]['greedy_reached']} of "
            f"{N['factors'][0]['runs']} runs.", "", "## 1,000,000 frames on B: defaults against the `paper` preset", "",
            long_budget_table(N), "", "| test (preset against defaults) | p |", "|---|---|"]
    lb = N["long_budget"]["tests"]
    out += [f"| first success, Fisher | {p_text(lb['first_success_fisher'])} |",
            f"| first-success frames (censored), log-rank | {p_text(lb['first_success_logrank'])} |",
            f"| episodes, Mann-Whitney | {p_text(lb['episodes_mann_whitney'])} |",
            f"| behaviour success, last 100, Mann-Whitney | {p_text(lb['behaviour_mann_whitney'])} |",
            f"| greedy reaches target, Fisher | {p_text(lb['greedy_fisher'])} |"]
    sc = N["screening"]
    pt = sc["preset_tests"]
    out += ["", "## The screening (B, 3 seeds per reading) and the preset (10 seeds), as counts", "",
            "| reading | first success | within the paper's window | greedy reaches target | frames to first success "
            "(mean ± sd of those) | episodes |", "|---|---|---|---|---|---|"]
    for r in sc["readings"]:
        out.append(f"| {r['reading']} | {r['first'][0]}/{r['first'][1]} | {r['window'][0]}/{r['window'][1]} | "
                   f"{r['greedy'][0]}/{r['greedy'][1]} | {r['frames']} | {r['episodes']} |")
    for name, r in (("`paper` preset, 10 seeds", sc["preset"]), ("defaults, the same 10 seeds", sc["defaults"])):
        out.append(f"| {name} | {r['first'][0]}/{r['first'][1]} | {r['window'][0]}/{r['window'][1]} | "
                   f"{r['greedy'][0]}/{r['greedy'][1]} | {r['frames']} | {r['episodes']} |")
    out += ["", f"{sc['screened']} readings and combinations, {sc['runs']} runs: first success in {sc['first']} of "
            f"{sc['runs']}, {sc['window']} within the paper's window, greedy path reaching the target in "
            f"{sc['greedy']} of {sc['runs']} (baseline: {sc['baseline']['first'][0]}/{sc['baseline']['seeds']}). With "
            f"3 seeds a side the smallest two-sided Fisher p is {p_text(sc['smallest_p'])} (3 of 3 against 0 of 3): "
            "the screening cannot detect an effect on counts, only rule out a reading that makes the greedy path "
            "converge in most seeds.", "",
            f"Preset against defaults at 200,000 frames (10 seeds each): first success Fisher "
            f"{p_eq(pt['first_success_fisher'])}, within the window {p_eq(pt['window_fisher'])}. The per-seed "
            "frames and episodes of these runs are not in the repository (only the tables' means), so no log-rank or "
            "Mann-Whitney test can be made for them here.", "",
            "## Perturbation draws (oracle side, [`../perturbation/draws.md`](../perturbation/draws.md))", "",
            "| perturbed | draws | min-energy route still optimal | seed-2020 map: optimum's energy |",
            "|---|---|---|---|"]
    for pct, d in N["draws"]["levels"].items():
        out.append(f"| {pct} % | {d['draws']} | {d['route_optimal']}/{d['draws']} | {d['seed2020_energy']:.2f} |")
    pt2 = N["pretraining"]
    out += ["", "## Pre-training: fine-tuned from B against from scratch "
            "([`../pretraining/`](../pretraining/README.md))", "",
            "| budget | first success, fine-tuned | from scratch | Fisher p |", "|---|---|---|---|"]
    for label, key in (("200,000 frames", "full"), ("released at ε = 0.1, 50,000 frames", "eps01")):
        x = pt2[key]
        out.append(f"| {label} | {x['fine_tuned'][0]}/{x['fine_tuned'][1]} | {x['scratch'][0]}/{x['scratch'][1]} | "
                   f"{p_text(x['fisher_p'])} |")
    out += ["", "## The paper's values quoted", "",
            "Table 2 (Jiang et al. 2020): " + "; ".join(f"{k} {v}" for k, v in PAPER_TABLE2.items())
            + f". Table 3 (B + 1–4 %, one run each): first success after {num(lo)}–{num(hi)} frames, converged "
            f"after {num(PAPER_EPISODES[0])}–{num(PAPER_EPISODES[1])} episodes. §4.2.1: ε annealed from 1.0 to 0.1 "
            "over the first 3600 frames."]
    return "\n".join(out) + "\n"


def long_budget_table(N: dict[str, Any]) -> str:
    """The summary rows of protocol/long_budget.md (and statistics.md): one per sweep."""
    lb = N["long_budget"]
    d, p = lb["defaults"], lb["preset"]
    lines = ["| sweep | seeds | first success | KM median frames [95 % CI] | before / within / after the paper's "
             "window | greedy reaches target | min-energy optimal | converged (greedy) | episodes | behaviour "
             "success, last 100 | discounted gap (mean) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, x in (("defaults (`multirun/long1m`)", d), ("`paper` preset (`multirun/preset1m`)", p)):
        w = x["window"]
        lines.append(f"| {name} | {x['n']} | {x['first_success_count']}/{x['n']} | {km_text(x['km'])} | "
                     f"{w['before']} / {w['within']} / {w['after']} | {x['greedy_reached']}/{x['n']} | "
                     f"{x['optimal']}/{x['n']} | {x['converged']}/{x['n']} | {_range(x['episodes'])} | "
                     f"{split_text(x['behaviour_success'])} | {x['discounted_gap_mean']:.3f} |")
    return "\n".join(lines)


def claims_table(N: dict[str, Any]) -> str:
    """VERDICT.md's table of claims: every number from :func:`numbers`."""
    ex, pr, lb, dp = N["experiments"], N["protocol"], N["long_budget"], N["discrete_paper"]
    lo, hi = PAPER_WINDOW
    per_exp = ", ".join(f"{e} {ex[e]['first_success_count']}/{ex[e]['n']}" for e in PROTOCOL)
    kms = ", ".join(f"{e} {km_text(ex[e]['km'])}" for e in PROTOCOL)
    pk = pr["perturbed_km"]
    pw = pr["perturbed_window"]
    others = [e for e in PROTOCOL if e != "discrete"]
    beh_hi = max(max(ex[e]["behaviour_success"]) for e in others)
    dpb = dp["behaviour_success"]
    steps = [s for e in PROTOCOL for s in ex[e]["behaviour_median_steps"] if s is not None]
    opt = sorted({ex[e]["min_energy_steps"] for e in PROTOCOL})
    eps = [v for e in PROTOCOL for v in ex[e]["episodes"]]
    gaps = [ex[e]["discounted_gap_mean"] for e in PROTOCOL]
    optima = [ex[e]["discounted_optimum"] for e in PROTOCOL]
    reached_eg = [g for e in PROTOCOL for g in ex[e]["energy_gap"]]
    dr = N["draws"]["levels"]
    fac = {f["factor"]: f for f in N["factors"]}
    d1, p1, t1 = lb["defaults"], lb["preset"], lb["tests"]
    w1 = d1["window"]

    def fac_text(name: str) -> str:
        f = fac[name]
        return (f"{name}: first success {f['with'][0]}/{f['with'][1]} with, {f['without'][0]}/{f['without'][1]} "
                f"without (Fisher {p_eq(f['fisher_p'])}, log-rank {p_eq(f['logrank_p'])})")

    rows = [
        ("The agent finds the target (first success, Table 3 indicators 1–2; §4.1, §4.2)",
         f"**{against_window(pk)} than the paper on Table 3's maps"
         + (", and not in every seed**" if pw["never"] else "**") + " (the paper gives no frames for the others)",
         f"first success within 200,000 frames: {per_exp}. Kaplan-Meier median over all seeds (runs without a "
         f"success censored at 200,000; 95 % CI): {kms}. On B + 1–4 % (the maps of Table 3, whose one run each "
         f"succeeded at {num(lo)}–{num(hi)} frames): {pr['perturbed_first']} of {pr['perturbed_runs']} runs succeed, "
         f"KM median {km_text(pk)}; {pw['before']} before the paper's window, {pw['within']} within, {pw['after']} "
         f"after, {pw['never']} never. `discrete_paper`: {dp['first_success_count']}/{dp['n']}, KM median "
         f"{km_text(dp['km'])}"),
        ("The path converges (Table 3 indicator 3: 4,296–7,665 episodes)", "**not reproduced** under either reading",
         f"greedy path: reaches the target in {pr['greedy_reached']} of {pr['runs']} runs (rate "
         f"{boot_text(pr['greedy_rate'])}); behaviour (success rate of the last 100 training episodes): the discrete "
         f"map splits its seeds, {split_text(ex['discrete']['behaviour_success'])}; at most {beh_hi:.2f} in any seed "
         f"elsewhere; over the 7 experiments {boot_text(pr['behaviour_rate'])}. Median steps per episode "
         f"{_range(steps)} against the optimum's {_range(opt)}. `discrete_paper`: greedy {dp['greedy_reached']}/"
         f"{dp['n']}, behaviour {split_text(dpb)}. Episodes in 200,000 frames: {_range(eps)}, not the paper's "
         "thousands (an episode that fails runs to the 1000-step cap)"),
        ("\"Converges to the optimal path\" (§4.1, §4.2, Figs. 10, 16, 17)", "**not reproduced**",
         f"min-energy optimal greedy path in {pr['optimal']} of {pr['runs']} runs"
         + ("" if not reached_eg else
            f"; the one greedy path that reached the target costs {reached_eg[0]:.2f} more energy than the optimum"
            if len(reached_eg) == 1 else
            f"; the {len(reached_eg)} greedy paths that reached the target cost {_range(reached_eg, 2)} more energy "
            "than the optimum")),
        ("The discounted objective the agent optimises", "**not reached either**",
         f"gap between the oracle's optimal γ = 0.9 return and the greedy path's (mean per experiment): "
         f"{_range(gaps, 3)}; the optimal discounted values themselves are only {_range(optima, 3)} at these starts"),
        ("Robustness to 1–4 % perturbed cells (§4.2.2, Fig. 21): \"1–2 % leave the converged route untouched, "
         "3–4 % change it\"", "**no learned route to compare**; **oracle side: holds only as a tendency**",
         "over " + str(dr[1]["draws"]) + " draws per level the min-energy route stays optimal in "
         + ", ".join(f"{d['route_optimal']}/{d['draws']} ({pct} %)" for pct, d in dr.items())
         + "; with the seed-2020 maps the training runs use, only the 4 % map changes the optimum's energy "
         f"({dr[1]['seed2020_energy']:.2f} → {dr[4]['seed2020_energy']:.2f})"),
        ("Dueling, Double DQN and PER improve on DQN (§3.2.3)",
         "**PER: finds the target in more seeds; Double DQN and the dueling head: no detectable effect**; none makes "
         "the path converge",
         f"B, 4 agents × 2 replays × 10 seeds: {fac_text('PER')}; {fac_text('Double DQN')}; "
         f"{fac_text('dueling head')}; greedy path reaches the target in {fac['PER']['greedy_reached']} of "
         f"{fac['PER']['runs']}"),
        ("The path converges with five times the budget (1,000,000 frames)", "**not reproduced**",
         f"B, 10 seeds × 1,000,000 frames: first success in {d1['first_success_count']}/{d1['n']}, KM median "
         f"{km_text(d1['km'])}; {w1['before']} before the paper's window, {w1['within']} within, {w1['after']} after; "
         f"behaviour {split_text(d1['behaviour_success'])}; greedy reaches the target in {d1['greedy_reached']}/"
         f"{d1['n']}. The `paper` preset at 1,000,000 frames: {_range(p1['episodes'])} episodes per seed (the paper's "
         f"converged episodes: {num(PAPER_EPISODES[0])}–{num(PAPER_EPISODES[1])}), first success "
         f"{p1['first_success_count']}/{p1['n']}, KM median {km_text(p1['km'])}, greedy {p1['greedy_reached']}/"
         f"{p1['n']}; against the defaults: first success log-rank {p_eq(t1['first_success_logrank'])}, "
         f"episodes Mann-Whitney {p_eq(t1['episodes_mann_whitney'])}"),
    ]
    lines = ["| claim (section) | verdict | evidence (10 seeds each, 200,000 frames unless said; "
             "[`protocol/statistics.md`](protocol/statistics.md)) |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)


def pretraining_block(N: dict[str, Any]) -> str:
    f, e = N["pretraining"]["full"], N["pretraining"]["eps01"]
    return (f"Fine-tuned from B against trained from scratch, the same maps, seeds and budget: first success in "
            f"{f['fine_tuned'][0]} of {f['fine_tuned'][1]} against {f['scratch'][0]} of {f['scratch'][1]} (two-sided "
            f"Fisher {p_eq(f['fisher_p'])}); released at ε = 0.1, by the same frame: {e['fine_tuned'][0]} of "
            f"{e['fine_tuned'][1]} against {e['scratch'][0]} of {e['scratch'][1]} ({p_eq(e['fisher_p'])}). Starting "
            "from B's looping networks finds the target in fewer runs, not more.")


def screening_block(N: dict[str, Any]) -> str:
    sc = N["screening"]
    pt = sc["preset_tests"]
    pr_, df = sc["preset"], sc["defaults"]
    return (f"{sc['screened']} readings and combinations × 3 seeds ({sc['runs']} runs) on B: first success in "
            f"{sc['first']} of {sc['runs']}, {sc['window']} inside the paper's window, a greedy path reaching the "
            f"target in {sc['greedy']} of {sc['runs']} (the baseline's seeds 0–2: {sc['baseline']['first'][0]} of "
            f"{sc['baseline']['seeds']} first successes). Three seeds a side cannot detect an effect on a count (the "
            f"smallest two-sided Fisher p, 3 of 3 against 0 of 3, is {p_text(sc['smallest_p'])}); they can only rule "
            "out a reading under which the greedy path converges in most seeds, and none did. The `paper` preset with "
            f"10 seeds against the defaults' same 10: first success {pr_['first'][0]}/{pr_['first'][1]} against "
            f"{df['first'][0]}/{df['first'][1]} (Fisher {p_eq(pt['first_success_fisher'])}), inside the window "
            f"{pr_['window'][0]}/{pr_['window'][1]} against {df['window'][0]}/{df['window'][1]} ("
            f"{p_eq(pt['window_fisher'])}), greedy {pr_['greedy'][0]}/{pr_['greedy'][1]} against "
            f"{df['greedy'][0]}/{df['greedy'][1]}: no detectable effect on finding the target at 200,000 frames. Per "
            "reading: [`protocol/statistics.md`](protocol/statistics.md#the-screening-b-3-seeds-per-reading-and-the-"
            "preset-10-seeds-as-counts).")


# ---------------------------------------------------------------- writing

def replace_block(text: str, name: str, new: str, where: str) -> str:
    begin, end = BEGIN.format(name=name), END.format(name=name)
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise SystemExit(f"error: {where} needs one '{begin}' line before one '{end}' line")
    head, rest = text.split(begin, 1)
    return head + begin + "\n" + new.rstrip("\n") + "\n" + end + rest.split(end, 1)[1]


def json_ready(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, float):
        # 12 significant digits: the file is compared byte for byte (--check), and the last bits of a
        # p-value differ between machines' numerical kernels (a log-rank p in its 16th digit did)
        return float(f"{v:.12g}")
    if isinstance(v, dict):
        return {str(k): json_ready(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_ready(x) for x in v]
    return v


def outputs(root: Path = EXP) -> dict[Path, str]:
    """Every file this script writes, with its new text, from the tables under ``root``."""
    N = numbers(root)
    verdict = root / VERDICT.name
    long_budget = root / "protocol" / LONG_BUDGET.name
    vtext = replace_block(verdict.read_text(), "claims", claims_table(N), str(verdict))
    vtext = replace_block(vtext, "screening", screening_block(N), str(verdict))
    vtext = replace_block(vtext, "pretraining", pretraining_block(N), str(verdict))
    ltext = replace_block(long_budget.read_text(), "summary", long_budget_table(N), str(long_budget))
    return {verdict: vtext, long_budget: ltext,
            root / "protocol" / STATS_MD.name: statistics_md(N),
            root / "protocol" / STATS_JSON.name: json.dumps(json_ready(N), indent=1, ensure_ascii=False) + "\n"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a file differs")
    args = parser.parse_args(argv)
    stale = []
    for path, text in outputs().items():
        if args.check:
            if not path.is_file() or path.read_text() != text:
                stale.append(str(path.relative_to(ROOT)))
        else:
            path.write_text(text)
            print(f"wrote {path.relative_to(ROOT)}")
    if stale:
        print(f"error: not what the results tables give (edited by hand, or tables rebuilt without "
              f"experiments/verdict.py): {', '.join(stale)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
