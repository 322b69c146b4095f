"""experiments/peer/table.py: the peer README's tables come from the run rows and our experiments'
READMEs, unfinished seeds read "running", and nothing is invented or silently picked. Marked
``peers`` with the rest of the peer baseline."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest
from conftest import ROOT

pytestmark = pytest.mark.peers

spec = importlib.util.spec_from_file_location("peer_table", ROOT / "experiments" / "peer" / "table.py")
assert spec is not None and spec.loader is not None
table = importlib.util.module_from_spec(spec)
sys.modules["peer_table"] = table  # dataclasses look their module up there
spec.loader.exec_module(table)

CONVERGED = "| {c} | {r} | {o} | loop 9 | 0.5 ± 0.4 | 400 ± 400 (48) | 900 ± 600 | — | 0.1 ± 0.0 |"
PER_RUN = "| {c} | {s} | 200,000 | 258 | 2,147 | {first} | — | {greedy} | {gap} | 0.102 | {beh} | 1000 |"


def _readme(path: Path, condition: str, rows: list[tuple[str, str, str, str]], reaches: str, optimal: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [CONVERGED.format(c=condition, r=reaches, o=optimal)]
    lines += [PER_RUN.format(c=condition, s=i, first=f, greedy=g, gap=gap, beh=b)
              for i, (f, g, gap, b) in enumerate(rows)]
    with path.open("a") as f:
        f.write("\n".join(lines) + "\n")


def _row(terrain: str, seed: int, frames: int = 200_000, **over) -> dict:
    r = {"kind": "budget", "env": "independent", "terrain": terrain, "perturb": 0.0, "max_frames": frames,
         "seed": seed, "final_outcome": "loop", "final_steps": 3, "final_energy": None, "final_optimal": False,
         "energy_gap": None, "goal_evaluations": 0, "evaluations": 200, "first_goal_eval": None,
         "first_optimal_eval": None,
         "behaviour_success": 0.0, "behaviour_median_steps": 1000.0, "episodes": 250,
         "first_train_goal": None, "fps": 480.0}
    r.update(over)
    return r


@pytest.fixture
def root(tmp_path: Path) -> Path:
    loop, hit = "loop after 3 steps", "reaches, energy 0.4, 48 steps"
    _readme(tmp_path / "experiments/discrete/README.md", "the paper's agent",
            [("13,164 / 221 s", hit, "0.15", "0.98"), ("—", loop, "—", "0.00")], "1 of 2", "0 of 2")
    for cond in ("the paper's agent", "the paper's agent, collector.total_frames=1000000"):
        _readme(tmp_path / "experiments/terrainB/README.md", cond, [("43,230 / 528 s", loop, "—", "0.04")],
                "0 of 1", "0 of 1")
    res = tmp_path / "benchmarks/results"
    res.mkdir(parents=True)
    rows = [_row("discrete", 0, final_outcome="goal", final_steps=48, final_energy=0.25, final_optimal=True,
                 energy_gap=0.0, goal_evaluations=120, first_goal_eval={"frames": 52_000},
                 first_optimal_eval={"frames": 61_000},
                 behaviour_success=0.91, behaviour_median_steps=52.0, first_train_goal={"frames": 2_190}),
            _row("discrete", 1), _row("B", 0),
            _row("B", 1, env="tables"), _row("B", 2, kind="to_optimum")]  # other protocols: not ours
    (res / "sb3_peer_full.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return tmp_path


def test_summary_and_per_seed_rows(root):
    text = table.block(root)
    lines = text.splitlines()
    assert lines[0] == table.START and lines[-1] == table.END
    assert ("| discrete | 200,000 | SB3 DQN, independent env | 2 of 5 (3 running) | 1 of 2 | 1 of 2 "
            "| 0.91, 0.00 | 1 of 2; 2,190 | — |") in lines
    assert ("| discrete | 200,000 | our paper agent (Double + Dueling + PER) | 2 of 2 | 1 of 2 | 0 of 2 "
            "| 0.98, 0.00 | 1 of 2; 13,164 | `experiments/discrete/README.md` (\"the paper's agent\") |") in lines
    # Rows of another env or protocol are not this table's: B has one finished seed, not three.
    assert ("| B | 200,000 | SB3 DQN, independent env | 1 of 5 (4 running) | 0 of 1 | 0 of 1 | 0.00 "
            "| 0 of 1 | — |") in lines
    assert "| B | 1,000,000 | SB3 DQN, independent env | 0 of 2 (2 running) | — | — | — | — | — |" in lines
    assert ("| discrete | 200,000 | 0 | reaches, energy 0.25, 48 steps (optimal) | yes | +0.00 | 120 of 200 "
            "| 52,000 | 61,000 | 0.91 | 52 | 250 | 2,190 | 480 |") in lines
    assert ("| discrete | 200,000 | 1 | loop after 3 steps | no | — | 0 of 200 | — | — | 0.00 | 1000 | 250 | — "
            "| 480 |") in lines
    running = [ln for ln in lines if "| running |" in ln]
    assert len(running) == 3 + 4 + 2 and all(ln.count("|") == 15 for ln in running)


def test_a_seed_twice_or_a_damaged_line_is_an_error(root):
    path = root / "benchmarks/results/sb3_peer_full.jsonl"
    with path.open("a") as f:
        f.write(json.dumps(_row("B", 0)) + "\n")
    with pytest.raises(SystemExit, match="seed 0 of B 200000 twice"):
        table.block(root)
    path.write_text('{"kind": "budget"\n')
    with pytest.raises(SystemExit, match="line 1 is not JSON"):
        table.block(root)


def test_our_rows_must_exist(root):
    (root / "experiments/terrainB/README.md").write_text("nothing here\n")
    with pytest.raises(SystemExit, match="no per-run rows of"):
        table.block(root)


def test_the_shipped_readme_is_up_to_date():
    assert table.main(["--check"]) == 0
