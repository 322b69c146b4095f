"""The entry points end to end, as a user runs them."""

import csv
import json

import pytest
from conftest import run_module
from helpers import TINY
from rerun.chunk import RrdReader

from hopper_rl.record.readback import row_counts

TIMING_KEYS = {"wall_seconds", "frames_per_second"}


def _run(tmp_path, *args):
    r = run_module("hopper_rl.run", *args, f"hydra.run.dir={tmp_path}", "progress=false")
    return r


def _summary_without_timings(path):
    s = json.loads((path / "summary.json").read_text())
    for k in TIMING_KEYS:
        s.pop(k)
    s.pop("vectorized", None)  # the engine's group timing (aggregate frames/s)
    if s["first_success"]:
        s["first_success"].pop("seconds")
    return s


@pytest.fixture(scope="module")
def fast_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("fast")
    r = _run(d, "agent=tabular", *TINY)
    assert r.returncode == 0, r.stderr[-2000:]
    return d, r


def test_run_writes_its_outputs(fast_run):
    d, r = fast_run
    for name in (".hydra/config.yaml", "episodes.csv", "evals.csv", "checkpoint.pt", "summary.json",
                 "recording.rrd"):
        assert (d / name).is_file(), name
    s = json.loads((d / "summary.json").read_text())
    assert set(s) >= {"frames", "episodes", "wall_seconds", "first_success", "converged_episode", "greedy",
                      "oracle"}
    assert set(s["greedy"]) >= {"path", "reached", "energy", "steps", "discounted_return"}
    assert set(s["oracle"]) >= {"min_energy", "min_energy_steps", "discounted_optimum"}
    with (d / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == s["episodes"]
    assert int(rows[-1]["frames"]) <= s["frames"]
    assert "OPTIMAL" in r.stdout + r.stderr  # the one-screen summary


def test_tiny_map_reaches_the_oracle_optimum(fast_run):
    d, _ = fast_run
    s = json.loads((d / "summary.json").read_text())
    plan = json.loads(run_module("hopper_rl.plan", *TINY).stdout)
    assert s["optimal"] and s["greedy"]["reached"]
    assert s["greedy"]["energy"] == plan["min_energy"]["energy"]
    assert s["greedy"]["path"] == plan["min_energy"]["path"]  # the unique 13-step detour
    assert s["oracle"]["min_energy_steps"] == plan["min_energy"]["steps"] == 13
    assert s["stopped_early"] and s["converged_episode"] is not None


def test_evaluate_reproduces_the_greedy_path(fast_run):
    d, _ = fast_run
    s = json.loads((d / "summary.json").read_text())
    r = run_module("hopper_rl.evaluate", f"checkpoint={d / 'checkpoint.pt'}")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["greedy"]["path"] == s["greedy"]["path"] and out["optimal"]


def test_recording_matches_summary(fast_run):
    d, _ = fast_run
    s = json.loads((d / "summary.json").read_text())
    counts = row_counts(d / "recording.rrd")
    assert counts["/metrics/steps"] == s["episodes"]
    assert counts["/metrics/qtarget"] == s["episodes"]
    assert any(c.num_rows for c in RrdReader(str(d / "recording.rrd")).stream())


def test_same_seed_same_summary(tmp_path):
    args = ["agent=double_dueling", "replay=prioritized", *TINY, "collector.total_frames=600", "record.mode=off",
            "agent.learning_starts=100", "eval.every_frames=200"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert _run(a, *args).returncode == 0 and _run(b, *args).returncode == 0
    assert _summary_without_timings(a) == _summary_without_timings(b)


@pytest.mark.parametrize("override,message", [
    ("agent.lr=-1", "agent.lr must be positive"),
    ("agent.batch_size=30000", "larger than the replay memory"),
    ("agent.eps_init=1.5", "agent.eps_init"),
    ("agent.gamma=0", "agent.gamma"),
    ("collector.total_frames=0", "collector.total_frames"),
    ("record.mode=loud", "record.mode"),
    ("terrain.start=[0,2]", "unreachable"),  # on the wall of detour6: cliffs all round
])
def test_bad_settings_fail_fast(tmp_path, override, message):
    r = _run(tmp_path, *TINY, "record.mode=off", override)
    assert r.returncode == 2, r.stderr[-1500:]
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("error: ") and message in lines[-1] and "Traceback" not in r.stderr
    assert not (tmp_path / "summary.json").exists()


def test_checked_names_agree_with_the_factories():
    # inputs.py spells the factories' names without importing torch; they must not drift apart
    from hopper_rl.agents.loss import OPTIMIZERS
    from hopper_rl.agents.networks import ACTIVATIONS
    from hopper_rl.env.hopper_env import START_MODES
    from hopper_rl.train import inputs

    assert sorted(inputs.OPTIMIZER_NAMES) == sorted(OPTIMIZERS)
    assert sorted(inputs.ACTIVATION_NAMES) == sorted(ACTIVATIONS)
    assert inputs.START_MODES == START_MODES


@pytest.mark.parametrize("override,message", [
    ("agent.optimizer=lbfgs", "agent.optimizer must be one of"),
    ("agent.activation=gelu", "agent.activation must be one of"),
    ("agent.loss_reduction=max", "agent.loss_reduction must be one of"),
    ("agent.hidden=[]", "at least one layer size for a dueling head"),
    ("agent.table=true", "agent.table needs env.observation=index"),
    ("agent.learning_reward={move_scale:0,step_cost:0,goal:0,hazard:-1}", "move_scale must be > 0"),
])
def test_agent_settings_are_checked_before_training(override, message):
    from helpers import compose_cfg

    from hopper_rl.errors import HopperError
    from hopper_rl.train.inputs import validate

    with pytest.raises(HopperError) as err:
        validate(compose_cfg(*TINY, override))
    assert message in str(err.value)
