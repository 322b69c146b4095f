"""``experiments/screens/run.py`` end to end at a tiny budget: it trains each condition's sweep,
writes a table per screen, and the table holds what the runs' summaries say."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUNNER = ROOT / "experiments" / "screens" / "run.py"
sys.path.insert(0, str(RUNNER.parent))

import run as screens  # noqa: E402

from analysis.stats import fisher_exact_p, mann_whitney_p  # noqa: E402


def _runner(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(RUNNER), *args], cwd=ROOT, capture_output=True, text=True)


def _rows(text: str, screen: str, exp: str) -> dict[str, list[str]]:
    """The table rows of ``screen`` on ``exp``, by condition."""
    section = text.split(f": `{screen}`\n")[1].split("\n## ")[0]
    block = section.split(f"### {exp}")[1].split("\n### ")[0]
    rows = [line.strip("|").split("|") for line in block.splitlines() if line.startswith("| ")]
    return {r[0].strip(): [c.strip() for c in r] for r in rows[1:]}  # rows[0]: the header


def test_the_runner_trains_two_screens_and_writes_tables_that_match_the_runs(tmp_path):
    root, out = tmp_path / "screens", tmp_path / "README.md"
    r = _runner("--screens", "init,gamma", "--exps", "discrete", "--seeds", "2", "--frames", "2000",
                "--root", str(root), "--out", str(out), "--note", "tiny test run")
    assert r.returncode == 0, r.stderr[-2000:]
    want = ["baseline", "weight_init_tutorial", "gamma0.95", "gamma0.99"]
    assert sorted(p.name for p in (root / "discrete").iterdir()) == sorted(want)
    log = json.loads((root / "commands.json").read_text())
    assert [e["condition"] for e in log] == want and all(e["rc"] == 0 for e in log)
    assert "seed=range(2)" in log[1]["command"] and "agent.weight_init=tutorial" in log[1]["command"]
    text = out.read_text()
    assert "**tiny test run**" in text and log[0]["commit"] in text
    base = screens.scores(screens.summaries(root / "discrete" / "baseline"), 2000)
    for screen, names in (("init", ["weight_init_tutorial"]), ("gamma", ["gamma0.95", "gamma0.99"])):
        rows = _rows(text, screen, "discrete")
        assert list(rows) == ["baseline", *names]
        for name in ["baseline", *names]:
            runs = screens.summaries(root / "discrete" / name)
            assert sorted(s["seed"] for _, s in runs) == [0, 1] and all(s["frames"] == 2000 for _, s in runs)
            row = rows[name]
            reached = sum(bool(s["greedy"]["reached"]) for _, s in runs)
            optimal = sum(bool(s["optimal"]) for _, s in runs)
            first = [s["first_success"]["frames"] for _, s in runs if s["first_success"]]
            assert row[2] == "2" and row[3] == f"{reached}/2" and row[5] == f"{optimal}/2"
            assert row[8] == f"{len(first)}/2"
            if name == "baseline":
                assert row[4] == row[6] == row[10] == "—"
                continue
            assert float(row[4]) == pytest.approx(fisher_exact_p(reached, 2, base["reached"], 2), abs=5e-4)
            assert float(row[6]) == pytest.approx(fisher_exact_p(optimal, 2, base["optimal"], 2), abs=5e-4)
            censored = [s["first_success"]["frames"] if s["first_success"] else 2001 for _, s in runs]
            assert float(row[10]) == pytest.approx(mann_whitney_p(censored, base["first_censored"]), abs=5e-4)
    # a second call trains nothing (every sweep complete) and writes the same tables
    again = _runner("--screens", "init,gamma", "--exps", "discrete", "--seeds", "2", "--frames", "2000",
                    "--root", str(root), "--out", str(out), "--note", "tiny test run")
    assert again.returncode == 0 and again.stdout.count(": done (") == 4
    assert out.read_text() == text


def test_the_prefill_screen_runs_on_this_engine_and_refuses_one_without_its_key(monkeypatch):
    screens.check_keys(["prefill"])  # agent.prefill_frames is in the config: no error
    # an engine (config) without the key: one line, before anything is trained
    monkeypatch.setattr(screens, "PREFILL_KEY", "agent.prefill_framez")
    with pytest.raises(SystemExit) as err:
        screens.check_keys(["prefill"])
    assert str(err.value) == ("error: screen 'prefill' needs agent.prefill_framez (a random memory pre-fill before "
                              "learning), which this engine does not have yet; add the key to the engine, then run it")


@pytest.mark.parametrize(("args", "message"), [
    (["--screens", "nope"], "error: unknown screen nope"),
    (["--exps", "terrainZ"], "error: --exps must name experiments in conf/exp/"),
    (["--seeds", "0"], "error: --seeds and --frames must be >= 1"),
])
def test_bad_runner_arguments_are_one_line_errors(args, message):
    with pytest.raises(SystemExit, match=message):
        screens.parse(args)


def test_every_screen_condition_composes_to_the_setting_it_names():
    # a typo in an override would only fail when the lead runs the screen: compose them all now
    from helpers import compose_cfg
    from omegaconf import OmegaConf

    base = compose_cfg("+exp=discrete")
    for name, overrides in screens.conditions([s for s in screens.SCREENS if s != "prefill"]).items():
        cfg = compose_cfg("+exp=discrete", *overrides)
        changed = name == "baseline" or overrides == ["+preset=tutorial"]
        for o in overrides:
            if o.startswith("+preset="):
                continue
            key, value = o.lstrip("+").split("=", 1)
            got = OmegaConf.select(cfg, key)
            if isinstance(got, (int, float)) and not isinstance(got, bool):
                assert float(got) == float(value), (name, o)
            else:
                assert str(got).lower() == value.lower(), (name, o)
            changed = changed or got != OmegaConf.select(base, key)
        assert changed, name  # each condition changes something from the defaults
