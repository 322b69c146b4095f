"""experiments/protocol/screening.py: every screened reading is a config the vectorised engine runs,
and the report's row counts what the run directories hold."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from helpers import compose_cfg

from hopper_rl.train.engine import check_supported
from hopper_rl.train.inputs import validate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments" / "protocol"))
import screening  # noqa: E402


@pytest.mark.parametrize("reading", screening.DEFAULT_READINGS)
def test_each_default_reading_is_a_valid_config_the_vectorised_engine_runs(reading):
    cfg = compose_cfg("+exp=terrainB", *screening.READINGS[reading])
    validate(cfg)
    check_supported(cfg)


def _job(d: Path, seed: int, first: dict | None, reached: bool, episodes: list[tuple[int, int]]) -> Path:
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text(f"- +exp=terrainB\n- seed={seed}\n")
    path = [[0, 0], [0, 1], [0, 0]] if not reached else [[0, 0], [0, 1]]
    (d / "summary.json").write_text(json.dumps({
        "seed": seed, "frames": 1000, "episodes": len(episodes), "first_success": first, "converged_episode": None,
        "greedy": {"reached": reached, "path": path}, "optimal": reached, "oracle": {"min_energy_steps": 55}}))
    rows = "\n".join(f"{i + 1},0,0,{steps},0,{success},0,0,0" for i, (steps, success) in enumerate(episodes))
    (d / "episodes.csv").write_text("episode,frames,seconds,steps,return,success,epsilon,loss,qtarget\n" + rows + "\n")
    return d


def test_report_row_counts_seeds_first_successes_and_the_paper_window(tmp_path):
    runs = [
        (_job(tmp_path / "0", 0, {"frames": 120_000, "episode": 300}, True, [(10, 0), (20, 1), (30, 1)]), None),
        (_job(tmp_path / "1", 1, {"frames": 90_000, "episode": 100}, False, [(40, 0), (50, 0)]), None),
        (_job(tmp_path / "2", 2, None, False, [(60, 0)]), None),
    ]
    runs = [(d, json.loads((d / "summary.json").read_text())) for d, _ in runs]
    r = screening.row("x", runs, "screen")
    assert r["first"] == "2/3" and r["first_in_window"] == "1/3" and r["first_frames"] == "105,000 ± 21,213"
    assert r["reached"] == "1/3" and r["optimal"] == "1/3" and r["fails"] == "loop 2"
    assert r["episodes"] == "2 ± 1" and r["mean_first"] == 105_000
    assert r["last100"] == "0.22 ± 0.38"  # success rates 2/3, 0, 0: mean 2/9, sd 0.385


def test_the_paper_preset_composes_with_an_experiment_and_the_vectorised_engine_runs_it():
    cfg = compose_cfg("+exp=terrainB", "+preset=paper")
    validate(cfg)
    check_supported(cfg)
    assert cfg.env.off_map == "hazard" and cfg.agent.name == "double_dueling" and cfg.env.max_steps == 1000


def test_readings_groups_runs_by_condition_not_by_seed_and_screening_by_experiment(tmp_path):
    # readings.py's row key: the +exp name and every override that changes what is learned; seeds
    # and output switches fall in the same row
    import readings

    def job(name: str, *overrides: str) -> Path:
        d = tmp_path / name / ".hydra"
        d.mkdir(parents=True)
        (d / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
        return d.parent

    a = job("0", "+exp=terrainB", "agent=dqn", "replay=uniform", "seed=0", "progress=False", "record.mode=off")
    b = job("1", "+exp=terrainB", "agent=dqn", "replay=uniform", "seed=1", "progress=False", "record.mode=off")
    c = job("2", "+exp=terrainB", "agent=dqn", "replay=prioritized", "seed=0")
    d = job("3", "+exp=discrete", "seed=4", "record.mode=off")
    assert readings.condition_of(a) == readings.condition_of(b) == "terrainB agent=dqn replay=uniform"
    assert readings.condition_of(c) == "terrainB agent=dqn replay=prioritized"
    assert readings.condition_of(d) == "discrete"
    # the screening files runs by experiment only: a reading's overrides must not hide its runs
    assert readings.experiment_of(a) == readings.experiment_of(c) == "terrainB"


def test_the_factor_comparison_uses_the_exact_fisher_test():
    # experiments/agents/compare.py: two-sided Fisher exact p against textbook values (Fisher's
    # tea-tasting table; the 1/9 vs 11/3 example), and symmetric in the table's orientation
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments" / "agents"))
    import compare

    assert compare.fisher_exact(3, 1, 1, 3) == pytest.approx(0.4857, abs=1e-4)
    assert compare.fisher_exact(1, 9, 11, 3) == pytest.approx(0.002759, rel=1e-3)
    assert compare.fisher_exact(9, 1, 3, 11) == pytest.approx(compare.fisher_exact(1, 9, 11, 3))
    assert compare.fisher_exact(20, 20, 20, 20) == pytest.approx(1.0)
