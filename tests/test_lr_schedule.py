"""agent.lr_end: the learning rate annealed linearly from agent.lr over agent.lr_anneal_steps
learning steps (hopper_rl/train/engine.py, Learners.lr_at): the step size every optimiser step
sees, the paper's constant one without it, a resumed group continuing the schedule, and one-line
refusals."""

from __future__ import annotations

import subprocess
import sys

import pytest
from helpers import TINY, compose_cfg

from hopper_rl.train import engine
from hopper_rl.train.engine import Job, train_group
from hopper_rl.train.inputs import prepare

FRAMES = ["collector.total_frames=400", "eval.every_frames=200", "agent.learning_starts=50", "progress=false",
          "record.mode=off"]


def _step_sizes(tmp_path, monkeypatch, *overrides: str) -> tuple[list[float], dict]:
    """The learning rate of each optimiser step of a one-agent run (a step pre-hook, torch.optim's)."""
    seen: list[float] = []
    build = engine.make_optimizer

    def spy(agent, loss):
        optimizer = build(agent, loss)
        optimizer.register_step_pre_hook(lambda opt, args, kwargs: seen.append(opt.param_groups[0]["lr"]))
        return optimizer

    monkeypatch.setattr(engine, "make_optimizer", spy)
    cfg = compose_cfg(*TINY, "agent=dqn", *FRAMES, *overrides)
    summary = train_group([Job(cfg, tmp_path, "t", prepare(cfg))])[0]
    return seen, summary


@pytest.mark.parametrize("optimizer", ["rmsprop", "adam"])
def test_every_step_uses_the_linear_schedule_then_holds_lr_end(tmp_path, monkeypatch, optimizer):
    seen, summary = _step_sizes(tmp_path, monkeypatch, f"agent.optimizer={optimizer}", "agent.lr=0.01",
                                "agent.lr_end=0.001", "agent.lr_anneal_steps=100")
    assert len(seen) == summary["updates"] > 100
    # update u (counted from 0) steps with 0.01 + (0.001 - 0.01) * min(1, u / 100)
    want = [0.01 - 0.009 * min(1.0, u / 100) for u in range(len(seen))]
    assert seen == pytest.approx(want, rel=1e-12, abs=0)
    assert seen[0] == 0.01 and seen[50] == pytest.approx(0.0055)
    assert seen[100:] == pytest.approx([0.001] * (len(seen) - 100))


def test_without_lr_end_every_step_uses_agent_lr(tmp_path, monkeypatch):
    seen, summary = _step_sizes(tmp_path, monkeypatch, "agent.lr=0.004")
    assert len(seen) == summary["updates"] > 0 and set(seen) == {0.004}


def test_a_schedule_that_ends_at_zero_freezes_the_network(tmp_path, monkeypatch):
    # lr_end = 0 after 10 updates: the weights the run ends with are those of update 10 (uniform
    # replay: PER's β is annealed over the run's frames, which would tell the two runs apart)
    from hopper_rl.safe_load import load_data_only

    frozen = ("replay=uniform", "agent.optimizer=adam", "agent.lr_end=0.0", "agent.lr_anneal_steps=10")
    _step_sizes(tmp_path / "a", monkeypatch, *frozen)
    short = compose_cfg(*TINY, "agent=dqn", *FRAMES, *frozen, "collector.total_frames=100")
    train_group([Job(short, tmp_path / "b", "t", prepare(short))])
    a = load_data_only(tmp_path / "a" / "checkpoint.pt")["qnet"]
    b = load_data_only(tmp_path / "b" / "checkpoint.pt")["qnet"]
    assert a.keys() == b.keys() and all((a[k] == b[k]).all() for k in a)  # 350 updates against 50


@pytest.mark.parametrize(("override", "message"), [
    ("agent.lr_end=0.01", "agent.lr_end must be in [0, agent.lr=0.0025], got 0.01"),
    ("agent.lr_end=-0.001", "agent.lr_end must be in [0, agent.lr=0.0025], got -0.001"),
    ("agent.lr_end=0.001", "agent.lr_end needs agent.lr_anneal_steps >= 1, got 0"),
])
def test_a_bad_schedule_is_refused_in_one_line(tmp_path, override, message):
    r = subprocess.run([sys.executable, "-m", "hopper_rl.run", *TINY, override, f"hydra.run.dir={tmp_path / 'run'}"],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run" / "summary.json").exists()
