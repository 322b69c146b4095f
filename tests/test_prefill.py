"""``agent.prefill_frames`` (issue 22 §2, §4.1.2's "up to 200 000 states are explored initially
during pre-training to enrich the memory"): uniform-random moves stored before frame 0, episodes
restarting as in training, nothing learned, logged or counted."""

from __future__ import annotations

import pytest
import torch
from helpers import TINY, compose_cfg

from hopper_rl.errors import HopperError
from hopper_rl.train import engine
from hopper_rl.train.engine import Job, train_group
from hopper_rl.train.inputs import prepare, validate

CAP = 20  # env.max_steps: short episodes, so the pre-fill's episodes also end by truncation


class _AfterPrefill(Exception):
    pass


def _cfg(*overrides: str):
    return compose_cfg(*TINY, "collector.total_frames=1000", "eval.every_frames=500", "agent.learning_starts=200",
                       f"env.max_steps={CAP}", *overrides)


def _memory_after_prefill(tmp_path, monkeypatch, *overrides: str) -> dict:
    seen = {}

    def stop(run):  # replaces the training loop: what the memory and the rovers hold at frame 0
        rows = run.learners.replay.storage.get(torch.arange(len(run.learners.replay))[None])
        seen.update(fields=run.learners.fields.view(rows[0]), frames=run.frames, cells=run.rovers.state.clone(),
                    steps=run.rovers.steps.clone(), start=run.rovers.start.clone(),
                    start_obs=run.rovers.obs[run.rovers.start[0, 0]], updates=run.learners.updates,
                    eps=float(run.learners.eps[0]), episodes=run.logs[0].episodes)
        raise _AfterPrefill

    monkeypatch.setattr(engine._GroupRun, "loop", stop)
    cfg = _cfg(*overrides)
    with pytest.raises(_AfterPrefill):
        train_group([Job(cfg, tmp_path / "run", "run", prepare(cfg))])
    return seen


def test_prefill_stores_random_episodes_and_leaves_frame_0_untouched(tmp_path, monkeypatch):
    m = _memory_after_prefill(tmp_path, monkeypatch, "agent.prefill_frames=700", "replay.size=5000")
    f = m["fields"]
    assert len(f["obs"]) == 700
    # the rovers, counters, ε and logs are those of a run without pre-fill
    assert m["frames"] == 0 and m["updates"] == 0 and m["episodes"] == 0 and m["eps"] == 1.0
    assert torch.equal(m["cells"], m["start"]) and int(m["steps"].sum()) == 0
    # uniform actions: each of the 4 within 5 standard errors of 700 / 4
    counts = torch.bincount(f["action"].long(), minlength=4)
    assert (counts - 175).abs().max() <= 5 * (700 * 0.25 * 0.75) ** 0.5
    # the stored moves are episodes: each move starts where the last ended, or at the start cell
    # after a terminal move (discount 0) or after CAP moves
    steps, restarts = 0, 0
    for i in range(699):
        steps += 1
        ended = float(f["discount"][i]) == 0.0 or steps == CAP
        if ended:
            assert torch.equal(f["obs"][i + 1], m["start_obs"]), i
            steps, restarts = 0, restarts + 1
        else:
            assert torch.equal(f["obs"][i + 1], f["next_obs"][i]), i
    assert torch.equal(f["obs"][0], m["start_obs"]) and restarts >= 700 // CAP - 1


def test_without_prefill_the_memory_is_empty_at_frame_0(tmp_path, monkeypatch):
    assert len(_memory_after_prefill(tmp_path, monkeypatch)["fields"]["obs"]) == 0


def test_prefill_fills_the_memory_so_learning_starts_at_the_first_frame(tmp_path):
    plain, prefilled = (train_group([Job(c, tmp_path / name, name, prepare(c))])[0] for name, c in
                        (("plain", _cfg()), ("prefill", _cfg("agent.prefill_frames=300"))))
    assert plain["updates"] == 801  # frames 200 .. 1000
    assert prefilled["updates"] == 1000  # frames 1 .. 1000: the memory already holds 300 transitions
    assert plain["frames"] == prefilled["frames"] == 1000  # pre-fill moves are not frames


def test_a_negative_prefill_is_a_one_line_error():
    with pytest.raises(HopperError, match="agent.prefill_frames must be >= 0, got -1"):
        validate(_cfg("agent.prefill_frames=-1"))
