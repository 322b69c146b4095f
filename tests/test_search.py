"""``python -m hopper_rl.search`` (issue 22 §4): a trial is one group of seeds x maps in the one
engine, its score the greedy optimal rate (+ the reached rate / 100); ``hydra/sweeper=repaired``
is Optuna's search over it (the search extra, ``make test-search``)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml
from helpers import compose_cfg
from omegaconf import OmegaConf

from analysis.stats import clopper_pearson, fisher_exact_p
from hopper_rl.errors import HopperError
from hopper_rl.search import OBJECTIVES, REACHED_WEIGHT, TRIAL, check_new_trial, job_overrides, late_optimal, score

ROOT = Path(__file__).resolve().parent.parent


def _search(*overrides: str):
    return compose_cfg(*overrides, config_name="search")


def test_a_trial_forwards_its_overrides_and_expands_the_objective_and_width():
    cfg = _search("search.objective=g1", "search.width=64")
    out = job_overrides(cfg, ["agent.lr=0.001", "search.objective=g1", "search.width=64", "env.observation=relative"])
    assert out == ["agent.lr=0.001", "env.observation=relative", *OBJECTIVES["g1"], "agent.hidden=[64,64]"]
    # the paper's objective and the agent's own width: only Table 2's gamma and reward
    assert job_overrides(_search(), []) == OBJECTIVES["paper"]


@pytest.mark.parametrize(("overrides", "task", "says"), [
    (("search.objective=g099goal1",), [],
     "search.objective must be one of paper, g1, g099_goal1, g1x10, g098x10, g0995x10, g099x10, g0999x10_goal100, "
     "g0999_goal10, "
     "got 'g099goal1'; "
     "did you mean g099_goal1?"),
    (("search.seeds=0",), [], "a trial needs search.seeds >= 1"),
    (("search.exps=[]",), [], "at least one map in search.exps or search.generated"),
    ((), ["seed=3"], "seed is set by the trial"),
    ((), ["+exp=terrainA"], "+exp is set by the trial"),
    ((), ["collector.total_frames=10"], "collector.total_frames is set by the trial"),
])
def test_a_trial_refuses_settings_it_would_replace(overrides, task, says):
    with pytest.raises(HopperError) as err:
        job_overrides(_search(*overrides), task)
    assert says in str(err.value)


def _finished_trial(d: Path, overrides: list[str], score: float = 0.0) -> None:
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    (d / TRIAL).write_text(json.dumps({"score": score, "jobs": 1, "frames": 10, "overrides": [], "per_job": [
        {"job": "discrete/seed0", "reached": False, "optimal": False, "energy": None, "first_success": None}]}))


def test_a_trial_never_overwrites_or_in_a_sweep_repeats_a_finished_one(tmp_path):
    _finished_trial(tmp_path / "20261221-010831-0", ["agent.lr=0.001", "search.width=64"])
    with pytest.raises(HopperError, match="already holds a finished trial"):
        check_new_trial(tmp_path / "20261221-010831-0", ["agent.lr=0.002"], sweep=True)
    # a continued study replaying the same parameters (in any order) is refused, naming the trial it repeats
    with pytest.raises(HopperError, match="finished trial 20261221-010831-0 .*another hydra.sweeper.sampler.seed"):
        check_new_trial(tmp_path / "20261221-042759-0", ["search.width=64", "agent.lr=0.001"], sweep=True)
    check_new_trial(tmp_path / "20261221-042759-0", ["search.width=64", "agent.lr=0.002"], sweep=True)
    # a single run by hand may train a finished trial's parameters again, in its own directory
    check_new_trial(tmp_path / "20261221-042759-0", ["search.width=64", "agent.lr=0.001"], sweep=False)
    # resume=true on the finished trial itself only scores it again (its jobs are finished)
    check_new_trial(tmp_path / "20261221-010831-0", ["agent.lr=0.001"], sweep=False, resume=True)


def test_the_report_numbers_trials_in_the_order_they_ran_across_launches(tmp_path):
    sys.path.insert(0, str(ROOT / "experiments" / "repaired"))
    from search_report import read_trials

    for name, lr in [("20261221-042759-10", 5), ("0", 1), ("20261221-042759-2", 4), ("20261221-010831-1", 3),
                     ("1", 2)]:
        _finished_trial(tmp_path / name, [f"agent.lr={lr}"])
    (tmp_path / "20261221-042759-11" / ".hydra").mkdir(parents=True)  # running: parameters, no trial.json
    (tmp_path / "20261221-042759-11" / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(["agent.lr=6"]))
    (tmp_path / ".hydra").mkdir()  # the sweep's own files are not trials
    trials, running = read_trials(tmp_path)
    assert [t["params"]["agent.lr"] for t in trials] == ["1", "2", "3", "4", "5"]
    assert [t["number"] for t in trials] == [0, 1, 2, 3, 4] and running == ["20261221-042759-11"]


def test_the_score_ranks_optimal_first_and_reaching_as_a_tie_break():
    def s(reached: bool, optimal: bool) -> dict:
        return {"greedy": {"reached": reached}, "optimal": optimal}

    one_optimal = score([s(True, True), s(False, False), s(False, False), s(False, False)])
    all_reach = score([s(True, False)] * 4)
    assert one_optimal == {"score": 0.25 + REACHED_WEIGHT * 0.25, "optimal_rate": 0.25, "reached_rate": 0.25,
                           "jobs": 4}
    assert all_reach["score"] == pytest.approx(REACHED_WEIGHT) and one_optimal["score"] > all_reach["score"]


def test_late_optimal_counts_the_last_quarters_min_energy_evaluations(tmp_path):
    head = "episode,frames,seconds,reached,energy,steps,discounted_return,energy_gap,value_change,path\n"
    rows = [(100, 1, 0.0), (700, 1, 0.0), (800, 1, 0.05), (900, 0, None), (1000, 1, 0.0)]
    text = head + "".join(f"1,{f},0.1,{r},{'' if g is None else 0.4 + g},3,0.0,{'' if g is None else g},0.1,\"[]\"\n"
                          for f, r, g in rows)
    (tmp_path / "evals.csv").write_text(text)
    # after 750 of 1000 frames: 800 (dearer), 900 (not reached), 1000 (optimal); 700's optimum is early
    assert late_optimal(tmp_path / "evals.csv", 1000) == pytest.approx(1 / 3)
    assert late_optimal(tmp_path / "evals.csv", 1000, late=0.5) == pytest.approx(2 / 4)
    assert late_optimal(tmp_path / "missing.csv", 1000) is None
    (tmp_path / "evals.csv").write_text(head)
    assert late_optimal(tmp_path / "evals.csv", 1000) is None


def test_trial_rows_reads_each_jobs_evaluations(tmp_path):
    sys.path.insert(0, str(ROOT / "experiments" / "repaired"))
    from trial_rows import report

    head = "episode,frames,seconds,reached,energy,steps,discounted_return,energy_gap,value_change,path\n"
    for job, rows in [("terrainB/seed1", [(500, 1, 0.0), (1000, 0, None), (1500, 1, 0.0), (2000, 1, 0.15)]),
                      ("generated9/seed0", [(500, 0, None), (1000, 0, None)])]:
        (tmp_path / job).mkdir(parents=True)
        (tmp_path / job / "evals.csv").write_text(head + "".join(
            f"1,{f},0.1,{r},{'' if g is None else 0.4 + g},3,0.0,{'' if g is None else g},0.1,\"[]\"\n"
            for f, r, g in rows))
    text = report([tmp_path], frames=2000, last=2)
    name = tmp_path.name
    assert f"| `{name}` | terrainB, seed 1 | reaches the goal (+0.15) | 2 | 1 | 500 |" in text
    assert f"| `{name}` | generated9, seed 0 (at 1 000 frames) | does not reach the goal | 0 | 0 | — |" in text
    # from the middle of the run on (frames > 1000): optimal at 1500, dearer at 2000
    assert f"{name} terrainB/1" in text and text.split(f"{name} terrainB/1")[1].split()[0] == "O."


def test_trial_stability_counts_losses_and_how_paths_fail(tmp_path):
    sys.path.insert(0, str(ROOT / "experiments" / "repaired"))
    from trial_rows import loop_start, stability

    assert loop_start([[0, 0], [0, 1], [0, 2], [0, 1]]) == 1 and loop_start([[0, 0], [0, 1]]) is None
    head = "episode,frames,seconds,reached,energy,steps,discounted_return,energy_gap,value_change,path\n"
    loop_far, loop_near = '"[[0, 0], [0, 1], [0, 2], [0, 3], [0, 2]]"', '"[[0, 0], [0, 1], [0, 0]]"'
    evals = {  # (reached, gap, path) per evaluation
        "terrainB/seed0": [(1, 0.0, '"[]"'), (0, None, loop_far), (1, 0.0, '"[]"'), (1, 0.2, '"[]"')],
        "terrainB/seed1": [(1, 0.0, '"[]"'), (1, 0.0, '"[]"'), (0, None, loop_near), (1, 0.0, '"[]"')],
    }
    for job, rows in evals.items():
        (tmp_path / job).mkdir(parents=True)
        (tmp_path / job / "evals.csv").write_text(head + "".join(
            f"1,{500 * (i + 1)},0.1,{r},{'' if g is None else 0.4 + g},3,0.0,{'' if g is None else g},0.1,{path}\n"
            for i, (r, g, path) in enumerate(rows)))
    line = stability([tmp_path], last=4, near=3).splitlines()[2]
    # losses: seed 0 after evaluations 1 and 3, seed 1 after evaluation 2, of 2 + 2 optimal ones
    # followed by another; loops starting at move 2 and at move 0 (both within 3 moves, one within 1)
    assert line == "| terrainB | 2 | 1 | 3 of 4 (75%) | 5 of 40 | 2 (2) | 1 |"
    assert stability([tmp_path], last=4, near=1).splitlines()[2].endswith("| 2 (1) | 1 |")


def test_clopper_pearson_gives_the_exact_binomial_interval():
    # the exact bounds, closed forms: 0 of n and n of n give (1 - 0.975^(1/n)) and its mirror
    assert clopper_pearson(0, 10) == pytest.approx((0.0, 1 - 0.025 ** (1 / 10)), abs=1e-9)
    assert clopper_pearson(10, 10) == pytest.approx((0.025 ** (1 / 10), 1.0), abs=1e-9)
    # scipy.stats.beta.ppf's values (k of n: the 0.025 quantile of Beta(k, n - k + 1), the 0.975 of
    # Beta(k + 1, n - k); at level 0.9, 0.05 and 0.95)
    assert clopper_pearson(7, 10) == pytest.approx((0.34755, 0.93326), abs=1e-5)
    assert clopper_pearson(1, 2) == pytest.approx((0.012579, 0.987421), abs=1e-6)
    assert clopper_pearson(9, 10, level=0.9) == pytest.approx((0.60584, 0.99488), abs=1e-5)
    with pytest.raises(ValueError, match="bad counts"):
        clopper_pearson(3, 2)


def test_trial_bar_rows_count_final_paths_per_map_over_trials(tmp_path):
    sys.path.insert(0, str(ROOT / "experiments" / "repaired"))
    from trial_rows import bar, rate

    assert [rate(x) for x in (0.0, 1.0, 0.6915, 0.99747, 0.0012)] == ["0", "1", "0.69", "0.997", "0.001"]
    head = "episode,frames,seconds,reached,energy,steps,discounted_return,energy_gap,value_change,path\n"
    # (reached, gap) at frames 250, 500, 750, 1000; two trials of one condition on one map, 3 jobs
    jobs = {"a/terrainB/seed0": [(0, None), (1, 0.0), (1, 0.0), (1, 0.0)],
            "a/terrainB/seed1": [(0, None), (0, None), (1, 0.0), (1, 0.3)],
            "b/terrainB/seed2": [(0, None), (0, None), (0, None), (0, None)]}
    for job, rows in jobs.items():
        (tmp_path / job).mkdir(parents=True)
        (tmp_path / job / "evals.csv").write_text(head + "".join(
            f"1,{250 * (i + 1)},0.1,{r},{'' if g is None else 0.4 + g},3,0.0,{'' if g is None else g},0.1,\"[]\"\n"
            for i, (r, g) in enumerate(rows)))
    lines = bar([tmp_path / "a", tmp_path / "b"], frames=1000, against=(0, 10)).splitlines()
    # final optimal: seed 0 only (1 of 3); first optimal 500 and 750 (median 625); late_optimal
    # (frames > 750): 1, 0, 0
    lo, hi = clopper_pearson(1, 3)
    p = fisher_exact_p(1, 3, 0, 10)
    assert lines[2] == f"| terrainB | 1 of 3 | {rate(lo)}–{rate(hi)} | {p:.2g} | 625 (500–750) | 0.33 |"
    with pytest.raises(SystemExit, match="3 of 3 on terrainB have not reached 1001 frames"):
        bar([tmp_path / "a", tmp_path / "b"], frames=1001, against=(0, 10))


def test_trial_curves_pool_jobs_per_map_and_refuse_mixed_protocols(tmp_path):
    sys.path.insert(0, str(ROOT / "experiments" / "repaired"))
    from curves import optimal_share

    head = "episode,frames,seconds,reached,energy,steps,discounted_return,energy_gap,value_change,path\n"

    def job(path: str, rows: list[tuple[int, float | None]], every: int = 500) -> None:
        (tmp_path / path).mkdir(parents=True)
        (tmp_path / path / "evals.csv").write_text(head + "".join(
            f"1,{every * (i + 1)},0.1,{r},{'' if g is None else 0.4 + g},3,0.0,{'' if g is None else g},0.1,\"[]\"\n"
            for i, (r, g) in enumerate(rows)))

    job("a/terrainB/seed0", [(0, None), (1, 0.0), (1, 0.0)])
    job("b/terrainB/seed1", [(1, 0.0), (1, 0.2), (1, 0.0)])
    job("a/discrete/seed0", [(0, None), (0, None), (1, 0.0)])
    curves = optimal_share([tmp_path / "a", tmp_path / "b"])
    assert curves["terrainB"] == ([500, 1000, 1500], [0.5, 0.5, 1.0], 2)
    assert curves["discrete"] == ([500, 1000, 1500], [0.0, 0.0, 1.0], 1)
    job("c/terrainB/seed2", [(1, 0.0), (1, 0.0), (1, 0.0)], every=1000)
    with pytest.raises(SystemExit, match="is not evaluated at the frames of"):
        optimal_share([tmp_path / "a", tmp_path / "c"])


def test_a_trial_trains_its_seeds_and_maps_as_one_group_and_scores_them(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hopper_rl.search", "search.frames=600", "search.seeds=2",
                        "search.first_seed=4", "search.objective=g099_goal1", "search.width=8", "agent.lr=0.004",
                        "search.generated=[3]", f"hydra.run.dir={tmp_path}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    trial = json.loads((tmp_path / "trial.json").read_text())
    names = [j["job"] for j in trial["per_job"]]
    assert names == ["discrete/seed4", "discrete/seed5", "terrainB/seed4", "terrainB/seed5",
                     "generated3/seed4", "generated3/seed5"]
    summaries = [json.loads((tmp_path / n / "summary.json").read_text()) for n in names]
    # the score from the runs' own summaries, recomputed here
    optimal = sum(bool(x["optimal"]) for x in summaries) / 6
    reached = sum(bool(x["greedy"]["reached"]) for x in summaries) / 6
    assert trial["score"] == pytest.approx(optimal + REACHED_WEIGHT * reached)
    assert f"score {trial['score']:.4f}" in r.stderr
    # the late evaluations' optimal fraction, per job from its evals.csv, and their mean
    late = [late_optimal(tmp_path / n / "evals.csv", 600) for n in names]
    assert [j["late_optimal"] for j in trial["per_job"]] == late and None not in late
    assert trial["late_optimal_rate"] == pytest.approx(sum(late) / 6)
    for name, x in zip(names, summaries, strict=True):
        assert x["frames"] == 600 and x["seed"] == int(name[-1])
        cfg = torch.load(tmp_path / name / "checkpoint.pt", weights_only=True)["config"]
        # every job: its map's experiment, the trial's overrides, the objective and the width
        assert cfg["agent"]["gamma"] == 0.99 and cfg["agent"]["lr"] == 0.004 and cfg["agent"]["hidden"] == [8, 8]
        assert cfg["agent"]["learning_reward"] == {"move_scale": 1.0, "step_cost": 0.0, "goal": 1.0, "hazard": -5.0}
        assert cfg["env"]["reward"]["goal"] == 10.0  # the scored reward is the environment's, unchanged
    paths = {json.dumps(summaries[i]["oracle"]["min_energy_path"]) for i in (0, 2, 4)}
    assert len(paths) == 3  # three maps
    generated = torch.load(tmp_path / names[4] / "checkpoint.pt", weights_only=True)["config"]["terrain"]
    assert (generated["_target_"], generated["index"]) == ("hopper_rl.terrain.generated", 3)
    # each job reads as a run directory, as hopper_rl.run's would (analysis: figures, Table 3): its
    # config the checkpoint's, its overrides the ones python -m hopper_rl.run would train it with
    from analysis.load import collect

    col = collect(tmp_path / "terrainB")
    assert [run.seed for run in col.runs] == [4, 5] and not col.problems
    for run in col.runs:
        trained = torch.load(run.path / "checkpoint.pt", weights_only=True)["config"]
        assert OmegaConf.to_container(run.config, resolve=True)["agent"] == trained["agent"]
        assert run.overrides[:2] == ["+exp=terrainB", f"seed={run.seed}"] and "agent.lr=0.004" in run.overrides
        assert run.overrides[-3:] == ["collector.total_frames=600", "record.mode=off", "progress=false"]
    assert len({run.condition for run in col.runs}) == 1  # the seed is the replicate, not the condition


def test_an_interrupted_trial_says_how_to_continue_and_resumes_to_its_frames(tmp_path):
    cmd = [sys.executable, "-m", "hopper_rl.search", "search.frames=2000", "search.seeds=1", "search.width=8",
           f"hydra.run.dir={tmp_path}"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    evals, deadline = tmp_path / "terrainB" / "seed0" / "evals.csv", time.monotonic() + 300
    # a first evaluation row: training (and its signal handler) has started, 1000 frames are left
    while not (evals.is_file() and len(evals.read_text().splitlines()) > 1) and time.monotonic() < deadline:
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signal.SIGTERM and "Traceback" not in err, err[-2000:]
    line = err.strip().splitlines()[-1]
    assert line.startswith("interrupted: ") and line.endswith(f"hydra.run.dir={tmp_path} resume=true"), line
    assert not (tmp_path / TRIAL).exists()
    before = evals.read_text()
    # forgetting resume=true is refused on one line, and the interrupted run is left as it was
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0, r.stderr[-2000:]
    assert "resume=true" in r.stderr and evals.read_text() == before
    r = subprocess.run([*cmd, "resume=true"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    for job in ("discrete/seed0", "terrainB/seed0"):
        summary = json.loads((tmp_path / job / "summary.json").read_text())
        # continued, not started again: a fresh run to 2000 frames would have resumes 0 and
        # rewrite the rows written before the signal
        assert summary["frames"] == 2000 and summary["resumes"] == 1, summary
    assert evals.read_text().startswith(before)
    trial = json.loads((tmp_path / TRIAL).read_text())
    assert trial["jobs"] == 2 and not any(o.startswith("resume") for o in trial["overrides"]), trial
    # resume=true on the finished trial trains nothing and scores it again from the same outputs
    finished = evals.read_text()
    r = subprocess.run([*cmd, "resume=true"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert evals.read_text() == finished and json.loads((tmp_path / TRIAL).read_text()) == trial
    assert json.loads((tmp_path / "terrainB/seed0/summary.json").read_text())["resumes"] == 1
    assert "resume=true" not in (tmp_path / "terrainB/seed0/.hydra/overrides.yaml").read_text()


def test_a_bad_trial_setting_is_one_line_and_exit_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hopper_rl.search", "search.objective=g099goal1",
                        f"hydra.run.dir={tmp_path}"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0, r.stderr
    assert "did you mean g099_goal1?" in r.stderr


@pytest.mark.search
def test_the_optuna_search_runs_trials_and_reports_the_best(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hopper_rl.search", "-m", "hydra/sweeper=repaired",
                        "hydra.sweeper.n_trials=3", "search.frames=400", "search.seeds=1",
                        f"hydra.sweep.dir={tmp_path}", f"hydra.sweeper.storage=sqlite:///{tmp_path / 'study.db'}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    dirs = sorted((d.parent for d in tmp_path.glob(f"*/{TRIAL}")), key=lambda d: int(d.name.rsplit("-", 1)[1]))
    assert len(dirs) == 3
    trials = [json.loads((d / TRIAL).read_text()) for d in dirs]
    best = yaml.safe_load((tmp_path / "optimization_results.yaml").read_text())
    assert best["best_value"] == pytest.approx(max(t["score"] for t in trials))
    space = yaml.safe_load((ROOT / "conf/hydra/sweeper/repaired.yaml").read_text())["params"]
    assert set(best["best_params"]) == set(space)
    # each trial's parameters reached its jobs: the width the sampler chose is each job's
    for d, t in zip(dirs, trials, strict=True):
        hydra_overrides = yaml.safe_load((d / ".hydra" / "overrides.yaml").read_text())
        width = next(o.split("=")[1] for o in hydra_overrides if o.startswith("search.width="))
        cfg = torch.load(d / t["per_job"][0]["job"] / "checkpoint.pt", weights_only=True)["config"]
        assert cfg["agent"]["hidden"] == [int(width)] * 2
    # the study continued in the same directory: with the same sampler seed its first trial would repeat
    # trial 0, which is refused in one line before anything is written over; with another seed it adds one
    kept = {d: (d / TRIAL).read_bytes() for d in dirs}
    storage = f"hydra.sweeper.storage=sqlite:///{tmp_path / 'study.db'}"
    again = [sys.executable, "-m", "hopper_rl.search", "-m", "hydra/sweeper=repaired", "search.frames=400",
             "search.seeds=1", f"hydra.sweep.dir={tmp_path}", storage, "hydra.sweeper.n_trials=1"]
    r = subprocess.run(again, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode != 0 and f"finished trial {dirs[0].name}" in r.stderr, r.stderr
    assert {d: (d / TRIAL).read_bytes() for d in dirs} == kept
    r = subprocess.run([*again, "hydra.sweeper.sampler.seed=1"], cwd=ROOT, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr
    assert len(list(tmp_path.glob(f"*/{TRIAL}"))) == 4 and {d: (d / TRIAL).read_bytes() for d in dirs} == kept
    # the report lists every trial with its score, and the best one
    out = tmp_path / "search.md"
    r = subprocess.run([sys.executable, "experiments/repaired/search_report.py", str(tmp_path), "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    rows = [line for line in text.splitlines() if line.startswith("| ") and line.split(" | ")[0][2:].isdigit()]
    assert [int(line.split(" | ")[0][2:]) for line in rows] == [0, 1, 2, 3]
    added = [p.parent for p in tmp_path.glob(f"*/{TRIAL}") if p.parent not in dirs]
    ran = [json.loads((d / TRIAL).read_text()) for d in [*dirs, *added]]  # in the order they ran
    scores = [t["score"] for t in ran]
    header = next(line for line in text.splitlines() if line.startswith("| trial | "))
    late = header.split(" | ").index("late optimal")
    assert [line.split(" | ")[late] for line in rows] == [
        "—" if t["late_optimal_rate"] is None else f"{t['late_optimal_rate']:.3f}" for t in ran]
    best_number = max(range(4), key=lambda i: scores[i])
    assert f"**Best trial: {best_number}, score {scores[best_number]:.3f}**" in text
    assert "search.frames" not in text.split("## Sensitivity")[1]  # fixed on the command line, not searched
