"""Reliability: bad input, determinism, interruption and resume, sweeps (docs/reliability.md).

Bad input goes through the real command lines (``python -m hopper_rl.run`` / ``hopper_rl.evaluate``);
the bad-checkpoint cases also run in-process (one subprocess of the evaluate CLI costs ~6 s of
torch imports), with a few of them, and all of them under ``-m slow``, through the CLI.
Interruptions are real signals: delivered to this process while ``train()`` runs in it (exact
continuation checks), or to a training subprocess (exit codes, files, ``rerun rrd verify``).
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import ROOT, run_module
from helpers import DATA, TINY, compose_cfg

import hopper_rl.train.engine as engine
from hopper_rl.errors import HopperError
from hopper_rl.evaluate import evaluate
from hopper_rl.train.checkpoint import load_checkpoint
from hopper_rl.train.engine import TrainingInterrupted, train
from hopper_rl.train.inputs import prepare

RERUN_CLI = Path(sys.executable).with_name("rerun")
TIMING = ("wall_seconds", "frames_per_second", "vectorized")  # vectorized: the group's aggregate frames/s
RESULT_FILES = ("summary.json", "checkpoint.pt", "episodes.csv", "evals.csv", "recording.rrd")
# small but complete: learning, target copies (every 20 updates), ε annealing, evaluations
PAPER_SMALL = ["collector.total_frames=120", "agent.learning_starts=40", "eval.every_frames=40",
               "agent.target_update_interval=20", "agent.eps_anneal_steps=50"]
FAST_SMALL = ["collector.total_frames=3000", "eval.every_frames=400"]


def comparable(summary: dict) -> dict:
    """A summary without what may differ between equal runs: timings, and how often it was resumed."""
    s = {k: v for k, v in summary.items() if k not in (*TIMING, "resumes")}
    if s["first_success"]:
        s["first_success"] = {k: v for k, v in s["first_success"].items() if k != "seconds"}
    return s


def csv_rows(path: Path) -> list[dict]:
    """A CSV log's rows without the wall-clock column."""
    with path.open(newline="") as f:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(f)]


def verify_rrd(path: Path) -> None:
    res = subprocess.run([str(RERUN_CLI), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


class SignalAtEvaluation:
    """Deliver real signals to this process at the n-th greedy evaluation of a train() call.

    The evaluation is a fixed point of the loop, so where the run stops is reproducible; the
    signal itself goes through the loop's handler exactly as a Ctrl-C or `kill` would."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, at: int, signums: tuple[int, ...] = (signal.SIGINT,)):
        self.at, self.signums, self.calls = at, signums, 0
        real = engine.greedy_rollout

        def rollout(*args: object, **kwargs: object) -> object:
            self.calls += 1
            if self.calls == self.at:
                for signum in self.signums:
                    os.kill(os.getpid(), signum)
            return real(*args, **kwargs)

        monkeypatch.setattr(engine, "greedy_rollout", rollout)

    def reset(self) -> None:
        self.calls = 0

    def disarm(self) -> None:
        self.at = 0


# =============================================================================================
# Bad input through the CLI: one line, non-zero exit, no traceback, nothing that looks like a result
# =============================================================================================
def _map_files(d: Path) -> dict[str, Path]:
    files = {
        "ragged.csv": "0,0,0\n0,0\n", "letters.csv": "0,0\n0,x\n", "empty.csv": "", "blank.csv": "\n  \n\n",
        "nan.csv": "0,0\n0,nan\n", "inf.csv": "0,inf\n0,0\n", "fraction.csv": "0,0.5\n0,0\n",
    }
    out = {}
    for name, text in files.items():
        (d / name).write_text(text)
        out[name] = d / name
    (d / "binary.csv").write_bytes(bytes(range(128, 256)))
    np.save(d / "nan.npy", np.array([[0.0, np.nan], [0.0, 0.0]]))
    np.save(d / "flat.npy", np.zeros(4))
    np.save(d / "fraction.npy", np.array([[0.5, 0.0], [0.0, 0.0]]))
    (d / "garbage.npy").write_bytes(np.random.default_rng(0).bytes(300))
    for name in ("binary.csv", "nan.npy", "flat.npy", "fraction.npy", "garbage.npy"):
        out[name] = d / name
    return out


MAP_CASES = {  # file -> expected message
    "ragged.csv": "ragged map", "letters.csv": "'x' is not an integer level", "empty.csv": "map file is empty",
    "blank.csv": "map file is empty", "nan.csv": "level is nan", "inf.csv": "level is inf",
    "fraction.csv": "'0.5' is not an integer level", "binary.csv": "not a text CSV file",
    "nan.npy": "NaN or infinite", "flat.npy": "non-empty 2-D array", "fraction.npy": "non-integer levels",
    "garbage.npy": "not a readable .npy array", "missing.csv": "map file not found",
}
DETOUR = ["terrain=file", f"terrain.path={DATA / 'detour6.csv'}"]
CELL_CASES = {  # overrides (on the 6 x 6 detour map) -> expected message
    "start off the map": (["terrain.start=[6,0]", "terrain.goal=[0,0]"], "start [6, 0] is off the 6 x 6 map"),
    "goal off the map": (["terrain.start=[0,5]", "terrain.goal=[0,-1]"], "goal [0, -1] is off the 6 x 6 map"),
    "start equals goal": (["terrain.start=[0,0]", "terrain.goal=[0,0]"], "start and goal are the same cell"),
    "goal unreachable": (["terrain.start=[0,2]", "terrain.goal=[0,0]"], "is unreachable"),  # on a wall
    "start not a cell": (["terrain.start=[0]", "terrain.goal=[0,0]"], "start must be a cell [x, y]"),
    "start and goal unset": ([], "needs terrain.start=[x,y] and terrain.goal=[x,y]"),
}
SETTING_CASES = {  # override (on TINY) -> expected message
    "agent.lr=-1": "agent.lr must be positive", "agent.lr=0": "agent.lr must be positive",
    "agent.lr=nan": "agent.lr must be a finite number",
    "agent.batch_size=30000": "larger than the replay memory", "agent.batch_size=0": "agent.batch_size must be >= 1",
    "replay.size=0": "replay.size must be >= 1",
    "agent.eps_init=1.5": "agent.eps_init must be in [0, 1]", "agent.eps_init=-0.1": "agent.eps_init must be in [0, 1]",
    "agent.eps_end=1.5": "agent.eps_end must be in [0, 1]", "agent.eps_end=-0.1": "agent.eps_end must be in [0, 1]",
    "agent.gamma=0": "agent.gamma must be in (0, 1]", "agent.gamma=1.5": "agent.gamma must be in (0, 1]",
    "agent.gamma=-0.5": "agent.gamma must be in (0, 1]",
    "collector.total_frames=0": "collector.total_frames must be > 0",
    "collector.total_frames=-100": "collector.total_frames must be > 0",
    "agent.target_update_interval=0": "agent.target_update_interval must be >= 1",
    "agent.target_tau=0": "agent.target_tau must be in (0, 1]",
    "agent.target_tau=1.5": "agent.target_tau must be in (0, 1]",
    "agent.hidden=[15,0]": "agent.hidden must list positive layer sizes",
    "env.num_envs=0": "env.num_envs must be >= 1", "env.max_steps=0": "env.max_steps must be >= 1",
    "env.off_map=wrap": "env.off_map must be one of", "env.observation=pixels": "env.observation must be one of",
    "env.reward.hop=0.5": "env.reward.hop must be <= 0", "eval.every_frames=0": "eval.every_frames must be > 0",
    "checkpoint.every_frames=-1": "checkpoint.every_frames must be >= 0", "record.mode=loud": "record.mode",
}
HYDRA_CASES = {  # refused while composing (the typed schemas, hopper_rl/schema.py): Hydra's message on one line, exit 2
    "agent=nope": "agent=nope: no such option", "replay=nope": "replay=nope: no such option",
    "nope=1": "Could not override 'nope'", "agent.nope=1": "Could not override 'agent.nope'",
    "agent.lr=abc": "agent.lr=abc: Value 'abc' of type 'str' could not be converted to Float",
    "collector.total_frames=2.5": "Value '2.5' of type 'float' could not be converted to Integer",
    "resume=maybe": "resume=maybe: Value 'maybe' is not a valid bool",  # a top-level key, typed by RunConfig
}


def _bad_input_cases(d: Path) -> dict[str, tuple[list[str], str, int]]:
    files = _map_files(d)
    cases: dict[str, tuple[list[str], str, int]] = {}
    for name, message in MAP_CASES.items():
        path = files.get(name, d / name)
        cases[f"map {name}"] = (["terrain=file", f"terrain.path={path}", "terrain.start=[0,0]",
                                 "terrain.goal=[1,1]"], message, 2)
    cases["map path unset"] = (["terrain=file", "terrain.start=[0,0]", "terrain.goal=[1,1]"],
                               "terrain.path is not set", 2)
    for name, (overrides, message) in CELL_CASES.items():
        cases[name] = ([*DETOUR, *overrides], message, 2)
    for override, message in SETTING_CASES.items():
        cases[override] = ([*TINY, override], message, 2)
    for override, message in HYDRA_CASES.items():
        cases[override] = ([*TINY, override], message, 2)
    return cases


BAD_INPUT_IDS = [f"map {n}" for n in MAP_CASES] + ["map path unset", *CELL_CASES, *SETTING_CASES, *HYDRA_CASES]
# Through the CLI in the default suite: a few of each kind (~1 s each); all of them with -m slow.
# Every case but Hydra's own also runs in-process (test_bad_input_in_process).
CLI_INPUT_IDS = ["map ragged.csv", "map nan.csv", "map nan.npy", "map missing.csv", "start off the map",
                 "start equals goal", "goal unreachable", "agent.lr=-1", "agent.lr=abc", "agent.batch_size=30000",
                 "agent.eps_end=1.5", "agent.gamma=1.5", "collector.total_frames=0", "agent=nope", "agent.nope=1"]


def _run_cases(d: Path, names: list[str]) -> dict[str, tuple]:
    """Bad-input cases through ``python -m hopper_rl.run``, three at a time (each takes ~1 s:
    the entry point checks its inputs before importing torch)."""
    cases = _bad_input_cases(d)

    def one(name: str) -> tuple[str, tuple]:
        overrides, message, code = cases[name]
        run_dir = d / "runs" / re.sub(r"[^A-Za-z0-9.]+", "_", name)  # '=' or '[' would break the override
        r = run_module("hopper_rl.run", *overrides, f"hydra.run.dir={run_dir}", "progress=false", timeout=300)
        return name, (r, run_dir, message, code)

    with ThreadPoolExecutor(max_workers=3) as pool:
        return dict(pool.map(one, names))


@pytest.fixture(scope="module")
def cli_input_runs(tmp_path_factory):
    return _run_cases(tmp_path_factory.mktemp("bad_inputs"), CLI_INPUT_IDS)


@pytest.fixture(scope="module")
def other_input_runs(tmp_path_factory):
    return _run_cases(tmp_path_factory.mktemp("bad_inputs_all"), [c for c in BAD_INPUT_IDS if c not in CLI_INPUT_IDS])


@pytest.mark.parametrize("case", [c for c in BAD_INPUT_IDS if c not in HYDRA_CASES])
def test_bad_input_in_process(tmp_path, case):
    overrides, message, _ = _bad_input_cases(tmp_path)[case]
    with pytest.raises(HopperError) as err:
        prepare(compose_cfg(*overrides))
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("case", sorted(HYDRA_CASES))
def test_bad_input_refused_while_composing_in_process(tmp_path, case):
    from hydra.errors import HydraException

    from hopper_rl.cli import one_line

    overrides, message, _ = _bad_input_cases(tmp_path)[case]
    with pytest.raises(HydraException) as err:
        compose_cfg(*overrides)
    assert message in one_line(err.value) and "\n" not in one_line(err.value)


@pytest.mark.parametrize("case", CLI_INPUT_IDS)
def test_bad_input_fails_cleanly(cli_input_runs, case):
    _check_failed_cleanly(*cli_input_runs[case])


@pytest.mark.slow
@pytest.mark.parametrize("case", [c for c in BAD_INPUT_IDS if c not in CLI_INPUT_IDS])
def test_bad_input_fails_cleanly_all(other_input_runs, case):
    _check_failed_cleanly(*other_input_runs[case])


def _check_failed_cleanly(r: subprocess.CompletedProcess, run_dir: Path, message: str, code: int) -> None:
    assert r.returncode == code, r.stderr[-1500:]
    assert "Traceback" not in r.stderr + r.stdout
    if code == 2:  # ours: exactly one line on stderr
        assert r.stderr.strip().splitlines() == [r.stderr.strip()], r.stderr
        assert r.stderr.startswith("error: ") and message in r.stderr, r.stderr
    else:
        assert message in r.stderr, r.stderr
    leftovers = [p.name for p in run_dir.iterdir()] if run_dir.exists() else []
    assert not set(leftovers) & set(RESULT_FILES), leftovers


def test_bad_input_is_reported_before_torch_loads(tmp_path):
    # -X importtime lists every module imported: a bad setting must fail before torch (4-5 s) loads
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "hopper_rl.run", *TINY, "agent.gamma=2",
                        f"hydra.run.dir={tmp_path}", "progress=false"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "error: agent.gamma must be in (0, 1], got 2" in r.stderr
    modules = {line.split("|")[-1].strip() for line in r.stderr.splitlines() if line.startswith("import time:")}
    assert "hydra" in modules and "torch" not in modules


# =============================================================================================
# Bad checkpoints: corrupted, foreign, damaged, or not matching the terrain
# =============================================================================================
@pytest.fixture(scope="module")
def good_checkpoints(tmp_path_factory):
    d = tmp_path_factory.mktemp("checkpoints")
    onehot, table = d / "onehot", d / "table"
    train(compose_cfg("agent=dqn", "replay=uniform", *TINY, *PAPER_SMALL, "env.observation=onehot"), onehot)
    train(compose_cfg("agent=tabular", *TINY, *FAST_SMALL), table)
    return onehot / "checkpoint.pt", table / "checkpoint.pt"


def _damaged(base: dict, **changes: object) -> dict:
    ckpt = dict(base)
    for key, value in changes.items():
        if value is None:
            ckpt.pop(key)
        else:
            ckpt[key] = value
    return ckpt


def _bad_checkpoints(d: Path, onehot: Path, table: Path) -> dict[str, tuple[Path, list[str], str]]:
    """name -> (checkpoint file, evaluate's terrain overrides, expected message)."""
    base = torch.load(onehot, weights_only=True)
    raw = onehot.read_bytes()
    (d / "random.pt").write_bytes(np.random.default_rng(1).bytes(4096))
    (d / "empty.pt").write_bytes(b"")
    (d / "truncated.pt").write_bytes(raw[: len(raw) // 2])
    torch.save({"weights": torch.zeros(3)}, d / "foreign.pt")
    torch.save([1, 2, 3], d / "list.pt")
    other_net = torch.nn.Sequential(torch.nn.Linear(36, 20), torch.nn.ReLU(), torch.nn.Linear(20, 4)).state_dict()
    nan_net = {k: torch.full_like(v, float("nan")) for k, v in base["qnet"].items()}
    dueling = {**base["config"], "agent": {**base["config"]["agent"], "dueling": True}}
    damaged = {
        "no_qnet.pt": _damaged(base, qnet=None), "other_net.pt": _damaged(base, qnet=other_net),
        "dueling_config.pt": _damaged(base, config=dueling), "nan_weights.pt": _damaged(base, qnet=nan_net),
        "bad_terrain.pt": _damaged(base, terrain={**base["terrain"], "levels": "not a map"}),
        "bad_config.pt": _damaged(base, config={"agent": {"name": "x"}}),
        "wrong_format.pt": _damaged(base, format="someone-else/3"),
    }
    for name, ckpt in damaged.items():
        torch.save(ckpt, d / name)
    other_map = ["terrain=discrete"]
    return {
        "random bytes": (d / "random.pt", [], "not a readable checkpoint"),
        "empty file": (d / "empty.pt", [], "not a readable checkpoint"),
        "truncated": (d / "truncated.pt", [], "not a readable checkpoint"),
        "foreign torch file": (d / "foreign.pt", [], "not a hopper_rl checkpoint"),
        "not a dict": (d / "list.pt", [], "not a hopper_rl checkpoint"),
        "wrong format": (d / "wrong_format.pt", [], "not a hopper_rl checkpoint"),
        "missing": (d / "missing.pt", [], "checkpoint not found"),
        "a directory": (d, [], "checkpoint not found"),
        "no network": (d / "no_qnet.pt", [], "'qnet' is missing"),
        "another network": (d / "other_net.pt", [], "network does not match"),
        "config says dueling": (d / "dueling_config.pt", [], "network does not match"),
        "NaN weights": (d / "nan_weights.pt", [], "NaN or infinite weights"),
        "damaged terrain": (d / "bad_terrain.pt", [], "checkpoint's terrain"),
        "damaged config": (d / "bad_config.pt", [], "checkpoint's config is damaged"),
        "onehot on another map": (onehot, other_map, "observation features"),
        "Q table on another map": (table, other_map, "network does not match its agent config or this terrain"),
    }


BAD_CHECKPOINT_IDS = ["random bytes", "empty file", "truncated", "foreign torch file", "not a dict", "wrong format",
                      "missing", "a directory", "no network", "another network", "config says dueling",
                      "NaN weights", "damaged terrain", "damaged config", "onehot on another map",
                      "Q table on another map"]
CLI_CHECKPOINT_IDS = ["random bytes", "onehot on another map"]  # ~6 s each (torch imports); the rest: -m slow


@pytest.fixture(scope="module")
def bad_checkpoints(good_checkpoints, tmp_path_factory):
    return _bad_checkpoints(tmp_path_factory.mktemp("bad_checkpoints"), *good_checkpoints)


def test_good_checkpoints_evaluate(good_checkpoints):
    for path in good_checkpoints:  # the damaged copies are made from these: they must work intact
        out = evaluate(compose_cfg(f"checkpoint={path}", config_name="evaluate"), False)
        assert out["greedy"]["path"][0] == [0, 5]


@pytest.mark.parametrize("case", BAD_CHECKPOINT_IDS)
def test_bad_checkpoint_is_one_line_error(bad_checkpoints, case):
    path, terrain, message = bad_checkpoints[case]
    with pytest.raises(HopperError) as err:
        evaluate(compose_cfg(f"checkpoint={path}", *terrain, config_name="evaluate"), bool(terrain))
    assert message in str(err.value) and "\n" not in str(err.value)


def _evaluate_cli(bad_checkpoints, case):
    path, terrain, message = bad_checkpoints[case]
    r = run_module("hopper_rl.evaluate", f"checkpoint={path}", *terrain)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-1500:]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]
    assert r.stdout == ""


@pytest.mark.parametrize("case", CLI_CHECKPOINT_IDS)
def test_bad_checkpoint_cli(bad_checkpoints, case):
    _evaluate_cli(bad_checkpoints, case)


@pytest.mark.slow
@pytest.mark.parametrize("case", [c for c in BAD_CHECKPOINT_IDS if c not in CLI_CHECKPOINT_IDS])
def test_bad_checkpoint_cli_all(bad_checkpoints, case):
    _evaluate_cli(bad_checkpoints, case)


# =============================================================================================
# Determinism: same config and seed, same summary, for every agent x replay
# =============================================================================================
COMBOS = [(a, r) for a in ("dqn", "double", "dueling", "double_dueling", "tabular") for r in ("uniform", "prioritized")]


@pytest.mark.parametrize("agent,replay", COMBOS)
def test_same_config_and_seed_same_summary(tmp_path, agent, replay):
    # the tabular agent evaluated late enough that it has learned before its rule can stop it (its
    # value sweeps and aimed exploration can settle the tiny map at the first evaluation, before
    # the memory holds a minibatch)
    small = [*FAST_SMALL, "eval.every_frames=1600"] if agent == "tabular" else PAPER_SMALL
    args = [f"agent={agent}", f"replay={replay}", *TINY, *small]
    cfg = compose_cfg(*args)
    assert cfg.replay.kind == replay and cfg.agent.name == agent
    a, b = train(cfg, tmp_path / "a"), train(cfg, tmp_path / "b")
    assert a["updates"] > 0 and a["episodes"] > 0  # something was learned and logged
    assert comparable(a) == comparable(b)
    assert csv_rows(tmp_path / "a" / "episodes.csv") == csv_rows(tmp_path / "b" / "episodes.csv")
    assert csv_rows(tmp_path / "a" / "evals.csv") == csv_rows(tmp_path / "b" / "evals.csv")


def test_another_seed_gives_another_run(tmp_path):
    # the comparison above has teeth: the seed reaches the network, exploration and replay
    args = ["agent=double_dueling", "replay=prioritized", *TINY, *PAPER_SMALL]
    a, b = train(compose_cfg(*args), tmp_path / "a"), train(compose_cfg(*args, "seed=1"), tmp_path / "b")
    assert csv_rows(tmp_path / "a" / "episodes.csv") != csv_rows(tmp_path / "b" / "episodes.csv")
    assert comparable(a) != comparable(b)


# =============================================================================================
# Interruption and resume, in-process: the resumed run ends exactly where the uninterrupted one does
# =============================================================================================
NO_STOP = ["eval.stop_rule=stable", "eval.stop_when_stable=0"]  # run to total_frames: the signal must come first
RESUME_CASES = {
    "paper agent, prioritized, SIGINT": (["agent=double_dueling", "replay=prioritized", *PAPER_SMALL],
                                         (signal.SIGINT,), 1),
    "dqn, 4 rovers from random starts, SIGTERM": (["agent=dqn", "replay=uniform", *PAPER_SMALL, "env.num_envs=4",
                                                   "env.start_mode=random"], (signal.SIGTERM,), 1),
    "fast, uniform, interrupted twice": (["agent=tabular", *FAST_SMALL, *NO_STOP], (signal.SIGINT,), 2),
    "fast, prioritized, SIGTERM": (["agent=tabular", "replay=prioritized", *FAST_SMALL, *NO_STOP],
                                   (signal.SIGTERM,), 1),
    # issue 11's readings: the segment sampler's trees and generator, the env's slip draws
    "paper readings (segments, slip, Eq. 14 head, layers per level), SIGINT": (
        ["agent=double_dueling", "replay=prioritized", "replay.sampling=segments", "env.slip=0.2",
         "agent.dueling_form=paper", "agent.layers_per_levels=2", "env.observation=relative", *PAPER_SMALL],
        (signal.SIGINT,), 1),
}


@pytest.mark.parametrize("case", list(RESUME_CASES))
def test_interrupt_and_resume_equals_uninterrupted(tmp_path, monkeypatch, case):
    args, signums, interruptions = RESUME_CASES[case]
    cfg = compose_cfg(*args, *TINY)
    reference = train(cfg, tmp_path / "reference")
    run = tmp_path / "run"
    hook = SignalAtEvaluation(monkeypatch, at=2, signums=signums)
    t0 = time.perf_counter()
    with pytest.raises(TrainingInterrupted) as stopped:
        train(cfg, run)
    for k in range(interruptions):
        exc = stopped.value
        assert exc.exit_code == 128 + signums[0] and 0 < exc.frames < cfg.collector.total_frames
        ckpt = load_checkpoint(run / "checkpoint.pt")
        assert ckpt["status"] == "interrupted" and ckpt["signal"] == signal.Signals(signums[0]).name
        assert not (run / "summary.json").exists()  # nothing that looks like a finished result
        assert len(csv_rows(run / "episodes.csv")) == ckpt["episodes"] == ckpt["resume"]["csv_rows"]["episodes"]
        hook.reset()
        if k + 1 < interruptions:
            with pytest.raises(TrainingInterrupted) as stopped:
                train(compose_cfg(*args, *TINY, "resume=true"), run)
    hook.disarm()
    resumed = train(compose_cfg(*args, *TINY, "resume=true"), run)
    spent = time.perf_counter() - t0
    assert resumed["resumes"] == interruptions
    assert comparable(resumed) == comparable(reference)
    # the seconds columns continue across each resume (the checkpoint's elapsed time): never back,
    # never past the time the interrupted and resumed runs took together
    for name in ("episodes.csv", "evals.csv"):
        with (run / name).open(newline="") as f:
            seconds = [float(row["seconds"]) for row in csv.DictReader(f)]
        assert seconds == sorted(seconds) and 0 <= seconds[0] and seconds[-1] <= spent, (name, seconds[-3:], spent)
    for name in ("episodes.csv", "evals.csv"):
        assert csv_rows(run / name) == csv_rows(tmp_path / "reference" / name), name
    assert json.loads((run / "summary.json").read_text()) == resumed
    assert load_checkpoint(run / "checkpoint.pt")["status"] == "finished"


def test_second_signal_stops_at_once(tmp_path, monkeypatch):
    handlers = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    SignalAtEvaluation(monkeypatch, at=2, signums=(signal.SIGINT, signal.SIGINT))
    with pytest.raises(KeyboardInterrupt):
        train(compose_cfg("agent=dqn", "replay=uniform", *TINY, *PAPER_SMALL), tmp_path)
    assert not (tmp_path / "summary.json").exists() and not (tmp_path / "checkpoint.pt").exists()
    assert len(csv_rows(tmp_path / "episodes.csv")) > 0  # what was logged is kept
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == handlers  # given back


def test_resume_after_hard_kill_uses_the_last_periodic_checkpoint(tmp_path, monkeypatch):
    # On disk after a SIGKILL at frame F: the last periodic checkpoint (frame P < F), CSV rows up to
    # F. Reproduced by putting the periodic checkpoint back after an interruption at F.
    # short episodes (step cap 10), so some end between the checkpoint and the kill
    args = ["agent=dqn", "replay=prioritized", *TINY, *PAPER_SMALL, "checkpoint.every_frames=30", "env.max_steps=10"]
    reference = train(compose_cfg(*args), tmp_path / "reference")
    run = tmp_path / "run"
    saved: list[bytes] = []
    real_save = engine.atomic_save

    def save(obj: dict, path: Path) -> None:
        real_save(obj, path)
        if obj["status"] == "periodic" and obj["frames"] == 60:
            saved.append(path.read_bytes())

    monkeypatch.setattr(engine, "atomic_save", save)
    hook = SignalAtEvaluation(monkeypatch, at=2)  # evaluations at 40, 80, 120: stops at frame 80
    with pytest.raises(TrainingInterrupted):
        train(compose_cfg(*args), run)
    hook.disarm()
    assert saved, "no periodic checkpoint at frame 60"
    rows_at_kill = len(csv_rows(run / "episodes.csv"))
    (run / "checkpoint.pt").write_bytes(saved[0])
    ckpt = load_checkpoint(run / "checkpoint.pt")
    assert ckpt["status"] == "periodic" and ckpt["episodes"] < rows_at_kill  # rows the checkpoint never saw
    assert ckpt["resume"]["csv_rows"]["evals"] < len(csv_rows(run / "evals.csv"))
    resumed = train(compose_cfg(*args, "resume=true"), run)
    assert comparable(resumed) == comparable(reference)
    assert csv_rows(run / "episodes.csv") == csv_rows(tmp_path / "reference" / "episodes.csv")


@pytest.fixture
def interrupted_run(tmp_path, monkeypatch):
    args = ["agent=dqn", "replay=uniform", f"terrain.path={tmp_path / 'map.csv'}", *PAPER_SMALL]
    shutil.copy(DATA / "detour6.csv", tmp_path / "map.csv")
    SignalAtEvaluation(monkeypatch, at=2)
    with pytest.raises(TrainingInterrupted):
        train(compose_cfg(*TINY, *args), tmp_path / "run")
    monkeypatch.undo()
    assert load_checkpoint(tmp_path / "run" / "checkpoint.pt")["episodes"] > 0
    return tmp_path, [*TINY, *args]


@pytest.mark.parametrize("case", ["fresh run over it", "another setting", "corrupted checkpoint", "map changed",
                                  "CSV rows lost", "resume state damaged"])
def test_resume_refuses_what_does_not_match(interrupted_run, case):
    d, args = interrupted_run
    run, extra, message = d / "run", ["resume=true"], None
    if case == "fresh run over it":
        extra, message = [], "holds an unfinished run (interrupted at frame"
    elif case == "another setting":
        extra = ["resume=true", "agent.lr=0.1"]
        message = "settings differ from the checkpoint's (agent.lr: 0.0025 -> 0.1"
    elif case == "corrupted checkpoint":
        (run / "checkpoint.pt").write_bytes(os.urandom(2048))
        message = "not a readable checkpoint"
    elif case == "map changed":
        (d / "map.csv").write_text((d / "map.csv").read_text().replace("3,3,3,3,0,3", "3,3,3,3,0,0"))
        message = "the terrain differs from the checkpoint's"
    elif case == "resume state damaged":  # e.g. written by another version of the code
        ckpt = torch.load(run / "checkpoint.pt", weights_only=True)
        del ckpt["resume"]["learner"]
        torch.save(ckpt, run / "checkpoint.pt")
        message = "damaged or incompatible checkpoint (KeyError: 'learner')"
    else:
        lines = (run / "episodes.csv").read_text().splitlines(keepends=True)
        (run / "episodes.csv").write_text("".join(lines[:1]))  # the header only
        message = "CSV logs do not match its checkpoint"
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    with pytest.raises(HopperError) as err:
        train(compose_cfg(*args, *extra), run)
    assert message in str(err.value)
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before  # nothing touched


def test_resume_of_a_finished_run_changes_nothing(tmp_path):
    args = ["agent=tabular", *TINY, *FAST_SMALL]
    first = train(compose_cfg(*args), tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert train(compose_cfg(*args, "resume=true"), tmp_path) == first
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    (tmp_path / "summary.json").unlink()  # killed between the final checkpoint and the summary
    assert train(compose_cfg(*args, "resume=true"), tmp_path) == first
    assert json.loads((tmp_path / "summary.json").read_text()) == first


def test_resume_without_checkpoint_starts_fresh(tmp_path, capfd):
    args = ["agent=tabular", *TINY, *FAST_SMALL]
    s = train(compose_cfg(*args, "resume=true"), tmp_path / "new")
    assert s["resumes"] == 0 and "starting from the beginning" in capfd.readouterr().err


# =============================================================================================
# Interruption through the CLI: exit codes, files, recordings, resume=true
# =============================================================================================
CLI_TOTAL = 4000
CLI_RUN = ["agent=dqn", "replay=uniform", *TINY, "env.num_envs=8", "env.start_mode=random",
           f"collector.total_frames={CLI_TOTAL}", "eval.every_frames=400"]


GATED_RUN = ROOT / "tests" / "gated_run.py"


def _gate_env(gate: Path, file: str, rows: int, after_checkpoint: bool = False) -> dict[str, str]:
    """Environment for tests/gated_run.py: hold the run once ``file`` has ``rows`` rows, so a
    signal always arrives while it runs (a short run could otherwise finish first)."""
    gate.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "HOPPER_GATE_DIR": str(gate), "HOPPER_GATE_FILE": file, "HOPPER_GATE_ROWS": str(rows)}
    if after_checkpoint:
        env["HOPPER_GATE_AFTER_CHECKPOINT"] = "1"
    return env


def _start(run_dir: Path, *extra: str, env: dict[str, str]) -> tuple[subprocess.Popen, Path]:
    err = run_dir.parent / f"{run_dir.name}.stderr"
    with err.open("w") as f:
        proc = subprocess.Popen([sys.executable, str(GATED_RUN), *CLI_RUN, *extra, f"hydra.run.dir={run_dir}",
                                 "progress=false"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=f, env=env)
    return proc, err


def _held(gate: Path, proc: subprocess.Popen) -> None:
    _wait_for(lambda: (gate / "ready").exists(), proc)


def _wait_for(predicate, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert proc.poll() is None, "the run ended before it could be interrupted"
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def _rows(path: Path) -> int:
    return len(csv_rows(path)) if path.exists() else 0


def _check_consistent(run_dir: Path, summary: dict, total: int, evals_every: int = 400) -> None:
    assert summary["frames"] == total
    with (run_dir / "episodes.csv").open() as f:
        lines = f.read().splitlines()
    assert sum(line.startswith("episode,") for line in lines) == 1  # one header, however many resumes
    rows = csv_rows(run_dir / "episodes.csv")
    assert summary["episodes"] == len(rows) and [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))
    frames = [int(r["frames"]) for r in rows]
    assert frames == sorted(frames) and frames[-1] <= total
    evals = [int(r["frames"]) for r in csv_rows(run_dir / "evals.csv")]
    # every evaluation once, and one at the end
    assert evals == sorted({*range(evals_every, total + 1, evals_every), total})


@pytest.mark.parametrize("signum", [signal.SIGTERM, pytest.param(signal.SIGINT, marks=pytest.mark.slow)],
                         ids=["SIGTERM", "SIGINT"])
def test_cli_interrupt_then_resume(tmp_path, signum):
    run_dir, gate = tmp_path / "run", tmp_path / "gate"
    proc, err = _start(run_dir, env=_gate_env(gate, "run/episodes.csv", 2))
    _held(gate, proc)  # the run waits after its first 2 episode rows: the signal cannot come too late
    proc.send_signal(signum)
    (gate / "go").touch()
    assert proc.wait(timeout=120) == 128 + signum
    stderr = err.read_text()
    assert "Traceback" not in stderr and stderr.strip().splitlines()[-1].startswith("interrupted: interrupted by")
    assert "resume=true" in stderr
    ckpt = load_checkpoint(run_dir / "checkpoint.pt")
    assert ckpt["status"] == "interrupted" and 0 < ckpt["frames"] < CLI_TOTAL
    assert not (run_dir / "summary.json").exists()
    assert _rows(run_dir / "episodes.csv") == ckpt["episodes"] == ckpt["resume"]["csv_rows"]["episodes"]
    assert _rows(run_dir / "evals.csv") == ckpt["resume"]["csv_rows"]["evals"]
    verify_rrd(run_dir / "recording.rrd")

    r = run_module("hopper_rl.run", *CLI_RUN, f"hydra.run.dir={run_dir}", "resume=true", "progress=false")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["resumes"] == 1
    _check_consistent(run_dir, summary, CLI_TOTAL)
    verify_rrd(run_dir / "recording.rrd")
    verify_rrd(run_dir / "recording.resume1.rrd")
    from hopper_rl.record.readback import row_counts

    # the resumed file replays the earlier episodes: it alone shows the whole run
    assert row_counts(run_dir / "recording.resume1.rrd")["/metrics/steps"] == summary["episodes"]
    if signum == signal.SIGTERM:  # and it is the run that was never interrupted
        reference = train(compose_cfg(*CLI_RUN), tmp_path / "reference")
        assert comparable(summary) == comparable({**reference, "run_name": summary["run_name"]})


@pytest.mark.slow
def test_cli_hard_kill_then_resume(tmp_path):
    run_dir, gate = tmp_path / "run", tmp_path / "gate"
    # held once 6 episode rows were logged after the first periodic checkpoint appeared
    proc, _ = _start(run_dir, "checkpoint.every_frames=800",
                     env=_gate_env(gate, "run/episodes.csv", 6, after_checkpoint=True))
    _held(gate, proc)
    assert _rows(run_dir / "episodes.csv") > load_checkpoint(run_dir / "checkpoint.pt")["episodes"] + 5
    proc.kill()
    proc.wait(timeout=60)
    r = run_module("hopper_rl.run", *CLI_RUN, "checkpoint.every_frames=800", f"hydra.run.dir={run_dir}", "resume=true",
                   "progress=false")
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    _check_consistent(run_dir, summary, CLI_TOTAL)
    verify_rrd(run_dir / "recording.resume1.rrd")
    reference = train(compose_cfg(*CLI_RUN), tmp_path / "reference")
    assert comparable(summary) == comparable({**reference, "run_name": summary["run_name"]})


# =============================================================================================
# Sweeps: a job with bad input is reported; every other job completes
# =============================================================================================
def test_sweep_survives_a_bad_job(tmp_path):
    (tmp_path / "good.csv").write_text((DATA / "detour6.csv").read_text())
    maps = f"{DATA / 'detour6.csv'},{tmp_path / 'missing.csv'},{tmp_path / 'good.csv'}"
    r = run_module("hopper_rl.run", "-m", "hydra/launcher=basic", "terrain=file", f"terrain.path={maps}",
                   "terrain.start=[0,5]", "terrain.goal=[0,0]", "agent=dqn", "replay=uniform", *PAPER_SMALL,
                   "progress=false", f"hydra.sweep.dir={tmp_path / 'sweep'}")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-3000:]
    errors = [line for line in r.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 2 and "job 1" in errors[0] and "map file not found" in errors[0]
    assert "1 sweep job(s) failed" in errors[1]
    for job in ("0", "2"):
        d = tmp_path / "sweep" / job
        summary = json.loads((d / "summary.json").read_text())
        assert summary["frames"] == 120 and summary["episodes"] == _rows(d / "episodes.csv")
        assert load_checkpoint(d / "checkpoint.pt")["status"] == "finished"
        verify_rrd(d / "recording.rrd")
        assert not (d / "failed.json").exists()
    failed = tmp_path / "sweep" / "1"
    assert "map file not found" in json.loads((failed / "failed.json").read_text())["error"]
    assert not set(p.name for p in failed.iterdir()) & set(RESULT_FILES)


@pytest.mark.slow
def test_sweep_interrupted_then_resumed(tmp_path):
    sweep = tmp_path / "sweep"
    args = ["-m", *TINY, "agent=dqn", "replay=uniform", "collector.total_frames=600", "seed=0,1,2", "progress=false",
            f"hydra.sweep.dir={sweep}"]
    gate = tmp_path / "gate"
    with (tmp_path / "stderr").open("w") as err:
        proc = subprocess.Popen([sys.executable, str(GATED_RUN), *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                                stderr=err, env=_gate_env(gate, "sweep/1/episodes.csv", 2))
    _held(gate, proc)  # job 1 waits after 2 episode rows
    proc.send_signal(signal.SIGTERM)
    (gate / "go").touch()
    assert proc.wait(timeout=120) == 143  # the interruption ends the sweep: job 2 never starts
    assert (sweep / "0" / "summary.json").exists() and not (sweep / "2").exists()
    assert f"hydra.sweep.dir={sweep} resume=true" in (tmp_path / "stderr").read_text()
    r = run_module("hopper_rl.run", *args, "resume=true")
    assert r.returncode == 0, r.stderr[-2000:]
    resumes = [json.loads((sweep / j / "summary.json").read_text())["resumes"] for j in "012"]
    assert resumes == [0, 1, 0]  # finished: left alone; interrupted: continued; never started: run
    for j in "012":
        _check_consistent(sweep / j, json.loads((sweep / j / "summary.json").read_text()), 600, evals_every=1000)
