"""experiments/repaired/score.py: a finished run is read from summary.json, one stopped early from
its last greedy evaluation; a path that reaches the goal above the minimum energy is not optimal."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parent.parent / "experiments" / "repaired" / "score.py"
HEADER = "episode,frames,seconds,reached,energy,steps,discounted_return,energy_gap,value_change,path\n"


def _module():
    spec = importlib.util.spec_from_file_location("repaired_score", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["repaired_score"] = mod
    spec.loader.exec_module(mod)
    return mod


def _run(root: Path, n: int, exp: str, summary: dict | None, evals: list[str], episodes: str = "") -> None:
    d = root / "cand" / str(n)
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text(f"- +exp={exp}\n- seed={n}\n")
    (d / "evals.csv").write_text(HEADER + "".join(e + "\n" for e in evals))
    if episodes:
        (d / "episodes.csv").write_text("episode,frames,seconds,steps,return,success,epsilon,loss,qtarget\n" + episodes)
    if summary is not None:
        (d / "summary.json").write_text(json.dumps(summary))


def test_score_reads_summaries_and_the_last_evaluation_of_stopped_runs(tmp_path):
    mod = _module()
    done = {"greedy": {"reached": True}, "optimal": True, "first_success": 1500, "frames": 200000, "wall_seconds": 9}
    _run(tmp_path, 0, "discrete", done, [])
    _run(tmp_path, 1, "discrete", {**done, "optimal": False, "greedy": {"reached": True}}, [])
    _run(tmp_path, 2, "terrainB", None, ['1,1000,1,1,0.4,55,0,0.0,0,"[]"', '2,2000,2,1,0.55,50,0,0.15,0,"[]"'])
    # an episode of 100 steps whose TD targets add up to 250: 2.5 per step; its success at frame 500
    _run(tmp_path, 3, "terrainB", None, ['1,1000,1,1,0.4,55,0,0.0,0,"[]"'],
         "1,400,1,100,0,0,1,0,1\n2,500,1,100,0,1,1,0,250\n")
    rows = {r["map"]: r for r in mod.score(tmp_path)}
    assert (rows["discrete"]["reached"], rows["discrete"]["optimal"], rows["discrete"]["finished"]) == (2, 1, 2)
    # seed 2's last evaluation reaches the goal 0.15 above the minimum: reached, not optimal
    assert (rows["terrainB"]["reached"], rows["terrainB"]["optimal"], rows["terrainB"]["finished"]) == (2, 1, 0)
    md = mod.markdown(mod.score(tmp_path))
    assert "| cand | discrete | 2/2 | 1/2 | 200,000 | 1,500, 1,500 | 0/0 | —, — | summary.json |" in md, md
    assert "| cand | terrainB | 2/2 | 1/2 | 1,000, 2,000 | —, 500 | 3/3 | —, 2.5 | evals.csv" in md, md
