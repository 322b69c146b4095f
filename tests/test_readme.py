"""The README's shell blocks, run on their literal text.

Every fenced ``bash`` block of README.md is preceded by a marker comment saying how it is checked:

- ``<!-- test: run -->``: run here, in the default suite, in README order;
- ``<!-- test: slow -->``: run here under ``-m slow`` (``make test-slow``): ``make run`` trains for minutes;
- ``<!-- test: ci -->``: every line is a line of ``.ci/run``, which CI runs (``make test``);
- ``<!-- test: no (reason) -->``: not run, for the reason given (a viewer window).

A block without a marker, or a shell block in another tag, fails. Each block runs as ``bash -e -c
TEXT`` (nothing substituted) from a mirror of the repository in a temporary folder: every top-level
entry symlinked (``.venv``, ``Makefile``, ``conf``, ...) except the output folders, so what the
commands write (``outputs/``, ``multirun/``) lands in the temporary folder, not in the checkout. The
``run`` blocks share one mirror, in README order: a later block reads what an earlier one wrote
(evaluate reads the trained checkpoint, analyse the sweep).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest
from conftest import ROOT

README = ROOT / "README.md"
MARKER = re.compile(r"<!-- test: (?P<kind>run|slow|ci|no)(?: \((?P<why>[^)]+)\))? -->\s*$")
FENCE = re.compile(r"^```(?P<tag>\S*)\s*$")
SHELL_TAGS = {"bash", "sh", "shell", "console", "zsh"}
NOT_MIRRORED = {".git", "outputs", "multirun", "site", ".pytest_cache", ".ruff_cache", ".hypothesis", "mutants"}


def readme_blocks(text: str) -> list[dict]:
    """Every fenced block of the README: its tag, its text, its line, and the marker before it."""
    lines = text.splitlines()
    blocks, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m or not m["tag"]:
            i += 1
            continue
        start = i
        j = i + 1
        while j < len(lines) and lines[j].strip() != "```":
            j += 1
        k = start - 1
        while k >= 0 and not lines[k].strip():
            k -= 1
        marker = MARKER.match(lines[k].strip()) if k >= 0 else None
        blocks.append({"tag": m["tag"], "text": "\n".join(lines[start + 1:j]), "line": start + 1,
                       "kind": marker["kind"] if marker else None, "why": marker["why"] if marker else None})
        i = j + 1
    return blocks


BLOCKS = [b for b in readme_blocks(README.read_text()) if b["tag"] in SHELL_TAGS]


def _id(b: dict) -> str:
    return f"line{b['line']}:" + b["text"].splitlines()[0][:60]


def test_every_shell_block_is_bash_and_says_how_it_is_checked():
    assert BLOCKS, "the README has no shell blocks"
    for b in BLOCKS:
        assert b["tag"] == "bash", f"README line {b['line']}: tag shell blocks as bash, not {b['tag']}"
        assert b["kind"], f"README line {b['line']}: a bash block needs a <!-- test: run|slow|ci|no (why) --> marker"
        if b["kind"] == "no":
            assert b["why"], f"README line {b['line']}: <!-- test: no (...) --> must say why"


def test_the_quick_start_runs_make_run_and_make_test():
    kinds = {b["text"].strip(): b["kind"] for b in BLOCKS}
    assert kinds.get("make run") == "slow" and kinds.get("make test") == "ci", kinds


@pytest.mark.parametrize("block", [b for b in BLOCKS if b["kind"] == "ci"], ids=_id)
def test_ci_blocks_are_what_ci_runs(block):
    ci = [line.split("#")[0].strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    for line in block["text"].splitlines():
        command = line.split("#")[0].strip()
        if command:
            assert command in ci, f"README line {block['line']}: {command!r} is not a command of .ci/run"


@pytest.fixture(scope="module")
def mirror(tmp_path_factory) -> Path:
    """The repository as symlinks in a temporary folder, so the README's commands write there."""
    venv = ROOT / ".venv" / "bin" / "python"
    assert venv.exists(), f"the README's commands use {venv.relative_to(ROOT)}: run `make test`, which creates it"
    # an out-of-date .venv would be reinstalled by the README's `make` from the mirror, as an
    # editable install of the temporary folder: refuse instead
    base = ROOT / ".venv" / ".installed-base"
    assert base.exists() and base.stat().st_mtime >= (ROOT / "pyproject.toml").stat().st_mtime, \
        "the .venv is older than pyproject.toml: run `make test` first, which brings it up to date"
    d = tmp_path_factory.mktemp("readme")
    for entry in ROOT.iterdir():
        if entry.name not in NOT_MIRRORED:
            (d / entry.name).symlink_to(entry)
    return d


def run_block(text: str, cwd: Path, timeout: float) -> subprocess.CompletedProcess:
    # make's own variables (ARGS=..., -j) from an outer `make test-slow` must not reach the README's make
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS", "MAKEOVERRIDES")}
    return subprocess.run(["bash", "-e", "-c", text], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("block", [b for b in BLOCKS if b["kind"] == "run"], ids=_id)
def test_run_blocks(block, mirror):
    r = run_block(block["text"], mirror, timeout=900)
    assert r.returncode == 0, f"README line {block['line']}:\n{block['text']}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    text = block["text"]
    # what the README says each one does
    if "hopper_rl.plan" in text:
        plan = json.loads(r.stdout)
        assert plan["reachable"] and plan["min_energy"]["path"], plan
    if "hopper_rl.run agent=tabular" in text:
        s = json.loads((mirror / "outputs" / "first" / "summary.json").read_text())
        assert s["optimal"], s
    if "hopper_rl.evaluate" in text:
        assert json.loads(r.stdout), r.stdout
    if "hopper_rl.run -m" in text:
        for seed in (0, 1):
            s = json.loads((mirror / "multirun" / "first" / str(seed) / "summary.json").read_text())
            assert s["seed"] == seed and s["optimal"], s
    if "python -m analysis " in text:
        report = mirror / "multirun" / "first" / "report"
        assert list(report.glob("*.png")) and list(report.glob("*.md")), sorted(report.iterdir())


@pytest.mark.slow
@pytest.mark.parametrize("block", [b for b in BLOCKS if b["kind"] == "slow"], ids=_id)
def test_slow_blocks(block, mirror):
    r = run_block(block["text"], mirror, timeout=1800)
    out = r.stdout + r.stderr
    assert r.returncode == 0, f"README line {block['line']}:\n{block['text']}\n{out[-4000:]}"
    if block["text"].strip() == "make run":
        # what the README says the main job writes and prints
        opened = re.search(r"open it with:\s+\S*rerun (multirun/\S+/sweep\.rrd)", out)
        assert opened, out[-3000:]
        sweep = mirror / opened.group(1)
        assert sweep.is_file()
        jobs = sorted(p for p in sweep.parent.iterdir() if p.is_dir() and p.name.isdigit())
        assert jobs, sorted(sweep.parent.iterdir())
        for job in jobs:
            for name in (".hydra", "run.log", "episodes.csv", "evals.csv", "checkpoint.pt", "recording.rrd",
                         "summary.json"):
                assert (job / name).exists(), (job, name)
        assert "first success" in out and "the paper" in out, out[-3000:]
        # beside the paper's agent, the pre-trained planner on the same map (its numbers against
        # the oracle: tests/test_make_run_screen.py)
        assert re.search(r"planner   : B\+4% \(jobs 0-7\): energy [\d.]+ in \d+ steps; oracle", out), out[-3000:]
