"""The sweep's end screen (``make run``'s last screen) beside the trained jobs: the committed
pre-trained planner scored on the same map, read back from the screen and checked against the
oracle; and the README's statement of what ``make run`` runs, checked against the Makefile."""

from __future__ import annotations

import json
import re
import shlex
import subprocess

import pytest
import torch
from conftest import ROOT, run_module
from helpers import TINY, compose_cfg

from hopper_rl.env import make_rewards
from hopper_rl.evaluate import PRETRAINED
from hopper_rl.oracle import build_model, min_energy_path
from hopper_rl.terrain import make_terrain
from hopper_rl.train.planner_eval import sweep_maps
from hopper_rl.train.report import format_planner_lines, format_sweep_summary

SWEEP = [*TINY, "agent=tabular", "env.num_envs=64", "eval.every_frames=1024", "agent.batch_size=256",
         "replay.size=20000", "record.mode=off", "collector.total_frames=2048", "progress=false"]
LINE = re.compile(r"^  planner   : (?P<terrain>\S+) \((?P<jobs>[^)]*)\): (?:energy (?P<energy>\S+) in (?P<steps>\d+) "
                  r"steps|no path \(\d+ steps\)); oracle (?P<opt>\S+) in (?P<opt_steps>\d+) steps: (?P<verdict>.+)$")


def _oracle() -> tuple[float, int]:
    """The exact min-energy path on the sweep's map, with the run's rewards."""
    cfg = compose_cfg(*SWEEP)
    best = min_energy_path(build_model(make_terrain(cfg.terrain), make_rewards(cfg.env.reward), str(cfg.env.off_map)))
    assert best is not None
    return best.energy, best.steps


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("screen") / "sweep"
    r = run_module("hopper_rl.run", "-m", *SWEEP, "seed=0,1", f"hydra.sweep.dir={d}", timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return d, r.stderr[r.stderr.index("hopper_rl sweep: 2 job(s)"):]


def _planner_rows(lines: list[str]) -> list[re.Match]:
    return [m for line in lines if (m := LINE.match(line))]


def test_the_end_screen_shows_the_pretrained_planner_at_the_oracles_optimum_on_the_same_map(sweep):
    d, screen = sweep
    energy, steps = _oracle()  # detour6: 0.0 in 13 steps
    assert f"optimum   : detour6: min energy {energy} in {steps} steps" in screen
    rows = _planner_rows(screen.splitlines())
    assert len(rows) == 1, screen  # both seeds train on one map: scored once
    m = rows[0]
    assert m["terrain"] == "detour6" and m["jobs"] == "jobs 0, 1"
    assert float(m["energy"]) == energy and int(m["steps"]) == steps
    assert float(m["opt"]) == energy and int(m["opt_steps"]) == steps
    assert m["verdict"] == "min-energy OPTIMAL"
    assert "beside it : this repo's pre-trained planner (checkpoints/pretrained.pt), zero-shot" in screen
    # the command it names prints the same measurement
    command = screen.splitlines()[screen.splitlines().index(m.group(0)) + 1].split("the same, as JSON: ")[1]
    out = subprocess.run(shlex.split(command), cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout)
    assert result["optimal"] is True and result["terrain"] == "detour6"
    assert result["greedy"]["energy"] == energy and result["greedy"]["steps"] == steps
    assert result["oracle"]["min_energy"] == energy and result["oracle"]["min_energy_steps"] == steps


def _broken_planner(path, a: int, b: int):
    """The committed planner with two of its edge model's move kinds swapped (0 walk, 1 roll, 4 blocked)."""
    ckpt = torch.load(PRETRAINED, map_location="cpu", weights_only=True)
    for k in ("edge.4.weight", "edge.4.bias"):
        ckpt["weights"][k][[a, b]] = ckpt["weights"][k][[b, a]].clone()
    torch.save(ckpt, path)
    return path


@pytest.mark.parametrize(("kinds", "verdict", "energy"), [
    ((0, 1), "reaches the goal, NOT optimal (+0.15 energy)", 0.15),  # walks read as rolls: a roll costs 0.05
    ((0, 4), "does NOT reach the goal", None),  # walks read as blocked: no way out
])
def test_a_planner_that_misses_the_optimum_is_reported_as_measured(sweep, tmp_path, kinds, verdict, energy):
    d, _ = sweep
    bad = _broken_planner(tmp_path / "broken.pt", *kinds)
    lines = format_planner_lines(sweep_maps(sorted(p for p in d.iterdir() if p.name.isdigit()), bad), bad)
    rows = _planner_rows(lines)
    assert len(rows) == 1, lines
    m = rows[0]
    opt, opt_steps = _oracle()
    assert float(m["opt"]) == opt and int(m["opt_steps"]) == opt_steps
    assert m["verdict"] == verdict
    assert (None if m["energy"] is None else float(m["energy"])) == energy
    assert f"checkpoint={bad}" in lines[lines.index(m.group(0)) + 1]


def test_the_end_screen_points_at_recordings_only_where_there_are_some(sweep, tmp_path):
    _, screen = sweep  # record.mode=off: no recording.rrd, so no command to open them
    assert "recordings: none in the job directories (record.mode=off writes none)" in screen
    assert "analysis.view" not in screen
    jobs = [tmp_path / "0", tmp_path / "1"]
    for d in jobs:
        d.mkdir()
    (jobs[1] / "recording.rrd").write_bytes(b"")
    text = format_sweep_summary(jobs, tmp_path)
    assert "recording.rrd, 1 of 2 job(s)" in text and "-m analysis.view" in text


def test_the_end_screen_can_leave_the_planner_out(tmp_path):
    d = tmp_path / "sweep"
    r = run_module("hopper_rl.run", "-m", *SWEEP, "collector.total_frames=1024", "seed=0", f"hydra.sweep.dir={d}",
                   "hydra.callbacks.sweep_summary.planner=null", timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    screen = r.stderr[r.stderr.index("hopper_rl sweep: 1 job(s)"):]
    assert "optimum   : detour6" in screen and "planner   :" not in screen and "beside it" not in screen


def _make_run_commands(text: str) -> list[str]:
    """Shell lines of ``text`` that run Python, with continuations joined and spaces collapsed."""
    joined = re.sub(r"\\\n\s*", " ", text)
    return [" ".join(line.split()) for line in joined.splitlines() if " -m hopper_rl.run " in line
            or " -m analysis.view " in line]


def test_the_readme_states_exactly_the_commands_make_run_runs():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## What the main job prints and writes")[1].split("\n## ")[0]
    block = re.search(r"```bash\n(.*?)```", section, re.S)
    assert block, "the README's main-job section shows make run's commands in a bash block"
    stated = _make_run_commands(block.group(1))
    # make -n prints the recipe without running it (nor the set-up: -o marks it done)
    dry = subprocess.run(["make", "-n", "-o", "setup", "-o", ".venv/.installed-base", "run",
                          "RUN_DIR=multirun/DATE/TIME"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert dry.returncode == 0, dry.stderr
    ran = _make_run_commands(dry.stdout)
    assert len(ran) == 2 and stated == ran, (stated, ran)
