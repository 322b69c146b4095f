"""Find and read the runs under a run or sweep directory, and group a sweep's jobs by condition.

A *run* directory holds ``.hydra/config.yaml`` (written before training starts) and, once it has
finished, ``summary.json``. A *sweep* directory is what ``python -m hopper_rl.run -m`` writes:
``multirun.yaml`` and one numbered sub-directory per job. A job with ``failed.json`` (bad input;
``hopper_rl.run`` writes it instead of ending the sweep) or without ``summary.json`` (crashed,
interrupted, still running) is reported as such; jobs that the sweep's parameters
promise but that have no directory at all are reported as missing. Nothing here raises on a
broken job: a report on a half-failed sweep is exactly when one is needed.
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from hopper_rl.config import changes_learning
from hopper_rl.errors import HopperError


def splits_conditions(key: str) -> bool:
    """Overrides that change how a run is logged, not what it learns (hopper_rl.config's one list),
    and the seed (the replicate) do not split conditions."""
    return key != "seed" and changes_learning(key)


@dataclass
class Run:
    """One finished run: its summary, its per-episode and per-evaluation logs, and its config."""

    path: Path
    job: str  # the job's directory name inside its sweep ("0", "1", ...) or the run directory's name
    overrides: list[str]
    config: DictConfig
    summary: dict[str, Any]
    episodes: dict[str, np.ndarray]
    evals: dict[str, np.ndarray]
    eval_paths: list[list[list[int]]]

    @property
    def seed(self) -> int:
        return int(self.summary.get("seed", self.config.get("seed", 0)))

    @property
    def condition(self) -> str:
        return condition_of(self.overrides)


@dataclass
class Problem:
    """A job that produced no usable run (failed, interrupted, still running or never started)."""

    job: str
    overrides: list[str]
    reason: str


@dataclass
class Collection:
    """Everything found under one input directory."""

    root: Path
    kind: str  # "run" or "sweep"
    runs: list[Run] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    expected_jobs: int | None = None

    def varying_keys(self) -> set[str]:
        """Condition keys whose value differs between runs (what the sweep swept, seeds aside)."""
        values: dict[str, set[str]] = {}
        for run in self.runs:
            kept = dict(_split(o) for o in condition_overrides(run.overrides))
            for key in kept.keys() | values.keys():
                values.setdefault(key, set()).add(kept.get(key, "<unset>"))
        return {k for k, v in values.items() if len(v) > 1}

    def common_overrides(self) -> list[str]:
        """Condition overrides shared by every run (shown once, not in every label)."""
        varying = self.varying_keys()
        if not self.runs:
            return []
        return [o for o in condition_overrides(self.runs[0].overrides) if _split(o)[0] not in varying]

    def groups(self) -> dict[str, list[Run]]:
        """Runs by condition, labelled by the overrides that vary between runs, seeds sorted.

        Runs differing only in the seed (and logging keys) are one condition; for a single run, or
        a sweep over seeds alone, the label is its full set of condition overrides."""
        varying = self.varying_keys()
        # An agent chosen by an exp file, not the command line, is in no override: name it from the
        # summary whenever the input mixes agents, so "paper's agent" and "agent=tabular" read as such.
        agents = {(r.summary.get("agent"), r.summary.get("replay")) for r in self.runs}
        out: dict[str, list[Run]] = {}
        for run in self.runs:
            kept = condition_overrides(run.overrides)
            label = " ".join(o for o in kept if _split(o)[0] in varying) if varying else " ".join(kept)
            if len(agents) > 1:
                rest = " ".join(o for o in label.split() if _split(o)[0] not in ("agent", "replay"))
                label = f"{run.summary.get('agent')}/{run.summary.get('replay')} {rest}".strip()
            out.setdefault(label or "default", []).append(run)
        return {k: sorted(v, key=lambda r: r.seed) for k, v in sorted(out.items())}


def override_key(override: str) -> str:
    key = override.split("=", 1)[0]
    return key.lstrip("+~")


def condition_overrides(overrides: list[str]) -> list[str]:
    """The overrides that change what a run learns: not the seed, logging or Hydra's own keys."""
    return [o for o in overrides
            if splits_conditions(override_key(o)) and not override_key(o).startswith("hydra")]


def condition_of(overrides: list[str]) -> str:
    return " ".join(condition_overrides(overrides)) or "default"


def _split(override: str) -> tuple[str, str]:
    key, _, value = override.partition("=")
    return key.lstrip("+~"), value


def slug(text: str) -> str:
    """A file-name-safe version of a condition label."""
    s = re.sub(r"[^A-Za-z0-9.]+", "_", text.replace("+exp=", "")).strip("_")
    return s[:120] or "default"


def _read_csv(path: Path) -> tuple[dict[str, np.ndarray], list[list[list[int]]]]:
    """Numeric columns as float arrays (empty cells -> NaN); a ``path`` column parsed from JSON."""
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}, []
    cols: dict[str, np.ndarray] = {}
    paths: list[list[list[int]]] = []
    for name in rows[0]:
        if name == "path":
            paths = [json.loads(r["path"]) if r["path"] else [] for r in rows]
            continue
        values = []
        for r in rows:
            v = r.get(name)
            try:
                values.append(float(v) if v not in (None, "") else np.nan)
            except ValueError:
                values.append(np.nan)
        cols[name] = np.asarray(values, dtype=np.float64)
    return cols, paths


def read_run(path: Path, job: str | None = None) -> Run | Problem:
    """Read one run directory; a :class:`Problem` if it did not finish or its files are unreadable."""
    overrides_file = path / ".hydra" / "overrides.yaml"
    overrides = [str(o) for o in OmegaConf.load(overrides_file)] if overrides_file.is_file() else []
    name = job or path.name
    summary_file = path / "summary.json"
    failed_file = path / "failed.json"  # hopper_rl.run writes it for a sweep job that failed on bad input
    if failed_file.is_file():
        try:
            error = json.loads(failed_file.read_text()).get("error", "?")
        except (OSError, ValueError):
            error = "failed.json unreadable"
        return Problem(name, overrides, f"failed: {error}")
    if not summary_file.is_file():
        return Problem(name, overrides, "no summary.json (the job failed, was interrupted or is still running)")
    try:
        summary = json.loads(summary_file.read_text())
        config = OmegaConf.load(path / ".hydra" / "config.yaml")
        episodes, _ = _read_csv(path / "episodes.csv")
        evals, eval_paths = _read_csv(path / "evals.csv")
    except (OSError, ValueError) as exc:
        return Problem(name, overrides, f"unreadable outputs: {' '.join(str(exc).split())}")
    assert isinstance(config, DictConfig)
    return Run(path, name, overrides, config, summary, episodes, evals, eval_paths)


def expected_job_count(sweep_dir: Path) -> int | None:
    """How many jobs the sweep's parameters expand to (Hydra's basic sweeper: the Cartesian
    product of the comma-separated values), or None if ``multirun.yaml`` cannot be read."""
    try:
        from hydra.core.override_parser.overrides_parser import OverridesParser

        cfg = OmegaConf.load(sweep_dir / "multirun.yaml")
        task = list(cfg.hydra.overrides.task)
        params = cfg.hydra.sweeper.get("params") or {}
        task += [f"{k}={v}" for k, v in params.items()]
        parsed = OverridesParser.create().parse_overrides(task)
    except Exception:  # noqa: BLE001 - any unreadable multirun.yaml just means "count unknown"
        return None
    count = 1
    for o in parsed:
        if o.is_sweep_override():
            count *= len(list(o.sweep_string_iterator()))
    return count


def collect(root: Path) -> Collection:
    """Read a run directory or a sweep directory (or a folder of either, searched recursively)."""
    root = Path(root)
    if not root.exists():
        raise HopperError(f"no such run or sweep directory: {root}")
    if not root.is_dir():
        raise HopperError(f"not a directory: {root} (give a run directory or a sweep directory)")
    if (root / ".hydra" / "config.yaml").is_file():
        found = read_run(root)
        col = Collection(root, "run", expected_jobs=1)
        (col.runs if isinstance(found, Run) else col.problems).append(found)  # type: ignore[arg-type]
        return col
    # A sweep (or a folder of sweeps): every directory holding .hydra/config.yaml is a job.
    job_dirs = sorted({p.parent.parent for p in root.rglob(".hydra/config.yaml")}, key=_job_sort_key)
    col = Collection(root, "sweep")
    if (root / "multirun.yaml").is_file():
        col.expected_jobs = expected_job_count(root)
    for d in job_dirs:
        found = read_run(d, str(d.relative_to(root)))
        (col.runs if isinstance(found, Run) else col.problems).append(found)  # type: ignore[arg-type]
    if col.expected_jobs is not None and col.expected_jobs > len(job_dirs):
        present = {d.name for d in job_dirs}
        for i in range(col.expected_jobs):
            if str(i) not in present:
                col.problems.append(Problem(str(i), [], "missing: no job directory (the sweep stopped before it)"))
    if not col.runs and not col.problems:
        raise HopperError(f"no runs under {root} (expected .hydra/config.yaml in a run directory or in sweep jobs)")
    return col


def _job_sort_key(p: Path) -> tuple:
    return tuple(int(s) if s.isdigit() else s for s in p.parts)


def _flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        out: dict[str, Any] = {}
        for k, v in node.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: node}


def config_differences(runs: list[Run]) -> list[str]:
    """Config keys (seed and logging aside) whose values differ between runs of one condition.

    Hydra composes each job's config when the job starts, so a config file edited while a sweep
    runs splits one "condition" into two; the report says so instead of averaging them."""
    flat = [_flatten(OmegaConf.to_container(r.config, resolve=False)) for r in runs]
    keys = set().union(*flat) if flat else set()
    diffs = []
    for key in sorted(keys):
        if not splits_conditions(key):
            continue
        values = {repr(f.get(key, "<unset>")) for f in flat}
        if len(values) > 1:
            diffs.append(f"{key}: {', '.join(sorted(values))}")
    return diffs
