"""A checkpoint is data, not code (README: Reliability).

A crafted ``.pt`` whose unpickling would run a function (here ``Path.touch`` on a marker file; it
could as well be ``os.system``) is refused by every entry point that reads one: ``hopper_rl.evaluate
checkpoint=PATH``, the warm start ``agent.init=PATH`` (both engines), ``resume=true`` of a single run
and of the vectorised launcher. Each gives one ``error:`` line and exit 2, the marker is never made,
and the directory's files are left as they were. And the checkpoints the project writes (finished
and resumable, both engines) are data only: ``torch.load(weights_only=True)`` reads them back and
resume, evaluate and the warm start work from them.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections import OrderedDict
from pathlib import Path

import pytest
import torch
from conftest import run_module
from helpers import TINY, compose_cfg

import hopper_rl.train.engine as engine
from hopper_rl.agents import make_qnet
from hopper_rl.agents.networks import QTable
from hopper_rl.agents.planner import load_planner
from hopper_rl.agents.warm_start import warm_start
from hopper_rl.errors import HopperError
from hopper_rl.evaluate import evaluate
from hopper_rl.train.checkpoint import load_checkpoint
from hopper_rl.train.engine import Job, job_status, train, train_group
from hopper_rl.train.inputs import prepare

REFUSED = "not a loadable checkpoint: not data-only"
FAST = ["agent=tabular", *TINY, "collector.total_frames=3000", "eval.every_frames=400"]
VECTORIZED = [*TINY, "collector.total_frames=1500", "eval.every_frames=500", "agent.learning_starts=100"]
# every part of a resumable checkpoint that is not data as TorchRL or the loop hold it: the replay
# memory (a TensorDict), prioritized replay's segment trees and Eq. 17's own, the last greedy
# evaluation and fixed-point check (dataclasses)
RESUMABLE = [*FAST, "replay=prioritized", "replay.sampling=segments", "eval.stop_rule=fixed_point",
             "checkpoint.every_frames=256", "eval.every_frames=128"]
PLAIN = (dict, OrderedDict, list, tuple, str, int, float, bool, type(None), torch.Tensor)


class Payload:
    """Unpickled, it makes ``marker`` (its ``__reduce__``): what a crafted file runs on a full load."""

    def __init__(self, marker: Path, shell: bool = False) -> None:
        self.marker, self.shell = marker, shell

    def __reduce__(self) -> tuple:
        if self.shell:
            return os.system, (f"touch '{self.marker}'",)
        return Path.touch, (self.marker,)


def files(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def unchanged(before: dict[str, bytes], d: Path) -> bool:
    """Every file that was there is still there, byte for byte (new ones, e.g. ``.hydra/``, may appear)."""
    after = files(d)
    return all(after.get(name) == data for name, data in before.items())


def assert_plain(node: object, where: str = "checkpoint") -> None:
    """Tensors and plain containers only, whatever else this process has allow-listed (tensordict
    allow-lists its TensorDict on import, so ``weights_only`` here would not catch one)."""
    assert type(node) in PLAIN, f"{where}: {type(node).__name__}"
    if isinstance(node, dict):
        for key, value in node.items():
            assert type(key) in (str, int), f"{where}: key {key!r}"
            assert_plain(value, f"{where}.{key}")
    elif isinstance(node, list | tuple):
        for i, value in enumerate(node):
            assert_plain(value, f"{where}[{i}]")


def comparable(summary: dict) -> dict:
    """A summary without what differs between equal runs: timings, how often it was resumed."""
    s = {k: v for k, v in summary.items() if k not in ("wall_seconds", "frames_per_second", "vectorized", "resumes")}
    if s["first_success"]:
        s["first_success"] = {k: v for k, v in s["first_success"].items() if k != "seconds"}
    return s


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    """A finished single-seed run (agent=tabular, ~1 s): the real checkpoint the crafted ones copy."""
    d = tmp_path_factory.mktemp("source") / "run"
    train(compose_cfg(*FAST), d)
    return d


def malicious(source: Path, path: Path, marker: Path, shell: bool = False, legacy: bool = False) -> Path:
    """``source``'s checkpoint with a payload beside its keys: everything the loaders check is in
    order, so only not unpickling it keeps the marker from being made. ``legacy``: torch's older
    (not zip) file format."""
    ckpt = torch.load(source / "checkpoint.pt", weights_only=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({**ckpt, "note": Payload(marker, shell)}, path, _use_new_zipfile_serialization=not legacy)
    return path


def assert_refused_cli(r: subprocess.CompletedProcess, marker: Path, sweep: bool = False) -> None:
    assert r.returncode == 2, r.stderr[-3000:]
    assert "Traceback" not in r.stdout + r.stderr, r.stderr[-3000:]
    errors = [line for line in r.stderr.splitlines() if line.startswith("error: ")]
    if sweep:  # the job's own line, and the sweep's report of its failed jobs last
        assert len(errors) == 2 and REFUSED in errors[0], r.stderr[-3000:]
        assert r.stderr.strip().splitlines()[-1].startswith("error: 1 sweep job(s) failed"), r.stderr[-3000:]
    else:  # one line on stderr, nothing else
        assert r.stderr.strip().splitlines() == errors and len(errors) == 1, r.stderr[-3000:]
        assert REFUSED in errors[0], errors
    assert not marker.exists()


# -- the crafted file: it would run, and nothing runs it -------------------------------------------------
def test_the_payload_runs_when_fully_unpickled(source, tmp_path):
    # the tests below have teeth: a full (weights_only=False) load of the file makes the marker
    marker = tmp_path / "marker"
    torch.load(malicious(source, tmp_path / "evil.pt", marker), weights_only=False)
    assert marker.exists()


@pytest.mark.parametrize("kind", ["Path.touch", "os.system", "legacy format"])
def test_load_checkpoint_refuses_it_in_one_line(source, tmp_path, kind):
    marker = tmp_path / "marker"
    evil = malicious(source, tmp_path / "evil.pt", marker, shell=kind == "os.system", legacy=kind == "legacy format")
    with pytest.raises(HopperError) as err:
        load_checkpoint(evil)
    assert str(err.value).startswith(f"{evil}: {REFUSED}") and "\n" not in str(err.value)
    if kind == "os.system":
        assert "posix.system" in str(err.value) or "nt.system" in str(err.value)  # what it would have run
    with pytest.raises(HopperError, match=REFUSED):  # a planner file is read the same way
        load_planner(evil)
    assert not marker.exists()


def test_evaluate_cli_refuses_it(source, tmp_path):
    marker, d = tmp_path / "marker", tmp_path / "d"
    evil = malicious(source, d / "checkpoint.pt", marker)
    before = files(d)
    r = run_module("hopper_rl.evaluate", f"checkpoint={evil}")
    assert_refused_cli(r, marker)
    assert r.stdout == "" and unchanged(before, d)


def test_warm_start_refuses_it(source, tmp_path):
    marker = tmp_path / "marker"
    evil = malicious(source, tmp_path / "evil.pt", marker)
    cfg = compose_cfg(*FAST, f"+agent.init={evil}")
    inputs = prepare(cfg)
    with pytest.raises(HopperError) as err:
        warm_start(QTable(inputs.terrain.levels.size), evil, inputs.terrain, cfg.agent, cfg.env)
    assert str(err.value).startswith(f"agent.init: {evil}: {REFUSED}") and "\n" not in str(err.value)
    with pytest.raises(HopperError, match=REFUSED):  # the single-seed loop
        train(cfg, tmp_path / "single")
    vec = compose_cfg(*VECTORIZED, f"+agent.init={evil}")
    with pytest.raises(HopperError, match=REFUSED):  # the vectorised engine
        train_group([Job(vec, tmp_path / "vec", "vec", prepare(vec))])
    assert not marker.exists()
    assert not (tmp_path / "single" / "checkpoint.pt").exists() and not (tmp_path / "vec" / "checkpoint.pt").exists()


def test_warm_start_cli_refuses_it(source, tmp_path):
    marker = tmp_path / "marker"
    evil = malicious(source, tmp_path / "init" / "checkpoint.pt", marker)
    before = files(evil.parent)
    run_dir = tmp_path / "run"
    r = run_module("hopper_rl.run", *FAST, f"+agent.init={evil}", f"hydra.run.dir={run_dir}", "progress=false",
                   "record.mode=off")
    assert_refused_cli(r, marker)
    assert unchanged(before, evil.parent) and not (run_dir / "checkpoint.pt").exists()


def test_resume_refuses_it(source, tmp_path):
    # a run directory as a finished run leaves it, but for its checkpoint
    marker, run_dir = tmp_path / "marker", tmp_path / "run"
    shutil.copytree(source, run_dir)
    malicious(source, run_dir / "checkpoint.pt", marker)
    before = files(run_dir)
    with pytest.raises(HopperError, match=REFUSED):  # in-process first: the same call the CLI makes
        train(compose_cfg(*FAST, "resume=true"), run_dir)
    assert files(run_dir) == before
    r = run_module("hopper_rl.run", *FAST, f"hydra.run.dir={run_dir}", "resume=true", "progress=false",
                   "record.mode=off")
    assert_refused_cli(r, marker)
    assert unchanged(before, run_dir)


def test_vectorized_launcher_resume_refuses_it(source, tmp_path):
    marker, sweep = tmp_path / "marker", tmp_path / "sweep"
    job_dir = sweep / "0"
    shutil.copytree(source, job_dir)
    malicious(source, job_dir / "checkpoint.pt", marker)
    before = files(sweep)
    cfg = compose_cfg(*VECTORIZED, "resume=true")
    with pytest.raises(HopperError, match=REFUSED):  # what the launcher calls for each job
        job_status(Job(cfg, job_dir, "0", prepare(cfg)))
    r = run_module("hopper_rl.run", "-m", *VECTORIZED, "seed=0", "hydra/launcher=vectorized", "resume=true",
                   "progress=false", "record.mode=off", f"hydra.sweep.dir={sweep}")
    assert_refused_cli(r, marker, sweep=True)
    assert unchanged(before, sweep)


# -- what the project writes is data, and still resumes, evaluates and warm-starts -----------------------
def test_a_resumable_checkpoint_is_data_and_resumes_exactly(tmp_path, monkeypatch):
    reference = train(compose_cfg(*RESUMABLE), tmp_path / "reference")
    saved: list[bytes] = []
    real_save = engine.atomic_save

    def save(obj: dict, path: Path) -> None:
        real_save(obj, path)
        if obj["status"] == "periodic" and not saved:
            saved.append(path.read_bytes())

    monkeypatch.setattr(engine, "atomic_save", save)
    run = tmp_path / "run"
    train(compose_cfg(*RESUMABLE), run)
    monkeypatch.undo()
    assert saved, "no periodic checkpoint"
    (run / "checkpoint.pt").write_bytes(saved[0])  # as a hard kill after it would leave the run
    ckpt = torch.load(run / "checkpoint.pt", weights_only=True)
    assert_plain(ckpt)
    resume = ckpt["resume"]
    # the parts that are not plain data in memory were converted: the replay memory and its batched
    # sampler's priorities, the tried moves of the fixed-point rule, the evaluations, the random stream
    replay = resume["learner"]["replay"]
    assert replay["size"] > 0 and replay["data"].shape[0] == replay["size"]
    assert {"priority", "block_sum", "block_min", "max_priority"} <= set(replay["sampler"])
    assert resume["tried"].any() and resume["log"]["evals"] and isinstance(resume["rng"], torch.Tensor)
    assert torch.serialization.get_unsafe_globals_in_checkpoint(run / "checkpoint.pt") == []
    resumed = train(compose_cfg(*RESUMABLE, "resume=true"), run)
    assert resumed["resumes"] == 1 and comparable(resumed) == comparable(reference)


def test_finished_checkpoints_are_data_and_evaluate_warm_start_and_resume(source, tmp_path):
    vec_dir = tmp_path / "vec"
    cfg = compose_cfg(*VECTORIZED, "resume=true")
    summary = train_group([Job(cfg, vec_dir, "vec", prepare(cfg))])[0]
    for run_dir in (source, vec_dir):
        path = run_dir / "checkpoint.pt"
        ckpt = torch.load(path, weights_only=True)
        assert_plain(ckpt)
        assert ckpt["status"] == "finished"
        assert evaluate(compose_cfg(f"checkpoint={path}", config_name="evaluate"), False)["greedy"]["path"][0] == [0, 5]
    assert job_status(Job(cfg, vec_dir, "vec", prepare(cfg))) == summary
    ckpt = torch.load(vec_dir / "checkpoint.pt", weights_only=True)
    qnet = make_qnet(cfg.agent, ckpt["obs_dim"])
    warm_start(qnet, vec_dir / "checkpoint.pt", prepare(cfg).terrain, cfg.agent, cfg.env)
    assert all(torch.equal(v, ckpt["qnet"][k]) for k, v in qnet.state_dict().items())
