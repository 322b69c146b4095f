"""``python -m hopper_rl.search``: one trial of a search over the paper's agent family (issue 22 §4).

    python -m hopper_rl.search agent.lr=0.001 search.objective=g1       # one trial, its score printed
    python -m hopper_rl.search -m hydra/sweeper=repaired                 # the Optuna search (extra: search)

A trial trains ``search.seeds`` seeds on each map of ``search.exps`` (``+exp=`` names) and of
``search.generated`` (indices of ``+exp=generated``: maps no experiment has) as **one
vectorised group** in the one engine (:func:`hopper_rl.train.engine.train_group`): its jobs differ
only in seed and terrain, so the 3 seeds x 2 maps of a trial cost one group's time, not six runs'.
Every other override of the trial (the sweeper's parameters, or the command line's) applies to
every job, after the experiment's own settings. Two search keys stand for several agent keys:
``search.objective`` (what the agent learns from: :data:`OBJECTIVES`) and ``search.width``
(``agent.hidden=[w, w]``).

The score, returned to the sweeper (Optuna maximises it) and printed: the fraction of jobs whose
final greedy path is min-energy optimal (the oracle's energy), plus 1/100 of the fraction that
reach the goal, so that among trials with no optimal path those that reach the goal rank first
(a tie-break only: one optimal job outweighs any number that only reach). The oracle only scores;
nothing from it enters training. Writes ``trial.json`` (the score, its parts, every job's
outcome, and beside the score each job's ``late_optimal``: the fraction of its greedy evaluations
in the last quarter of its frames that were min-energy optimal, :func:`late_optimal`) and, per
job, the run's usual outputs in ``EXP/seedN/`` of the trial's directory, with its ``.hydra/``
config and overrides: ``python -m analysis TRIAL/EXP`` reads a map's jobs as it reads a sweep's.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import hydra
import yaml
from hydra import compose
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from hopper_rl.cli import closest, continue_hint
from hopper_rl.errors import HopperError, exit_on_error
from hopper_rl.jsonfile import write_json

# What the agent learns from, by name (experiments/repaired/objectives.md: why each; the oracle's
# check that each one's optimum is the min-energy route on the seven experiments). `paper` is
# Table 2's: gamma 0.9 on the environment's reward. env.reward, which scores, is never changed.
OBJECTIVES: dict[str, list[str]] = {
    "paper": ["agent.gamma=0.9", "agent.learning_reward=null"],
    "g1": ["agent.gamma=1.0", "agent.learning_reward={move_scale:1.0,step_cost:0.001,goal:10.0,hazard:-5.0}"],
    "g099_goal1": ["agent.gamma=0.99", "agent.learning_reward={move_scale:1.0,step_cost:0.0,goal:1.0,hazard:-5.0}"],
    # g1 with the move rewards and step cost x10: action gaps of 0.02 (a step) and 0.5 (a roll)
    # against a value range of 15, where g1's are 0.001 and 0.05 against 15
    "g1x10": ["agent.gamma=1.0", "agent.learning_reward={move_scale:10.0,step_cost:0.01,goal:10.0,hazard:-5.0}"],
    # γ = 0.98 with the move rewards x10 and no step cost: the discount is the tie-break (contracting,
    # unlike γ = 1, where TD errors can hold a loop's values up), min-energy on all seven experiments
    "g098x10": ["agent.gamma=0.98", "agent.learning_reward={move_scale:10.0,step_cost:0.0,goal:10.0,hazard:-5.0}"],
    # the same with γ = 0.995: still contracting, and its optimum is the min-energy route on the seven
    # experiments and on all of the first 100 generated maps, where g098x10's is on 91
    # (objectives.md: the discount's pull towards fewer steps outweighs a detour's saving there)
    "g0995x10": ["agent.gamma=0.995", "agent.learning_reward={move_scale:10.0,step_cost:0.0,goal:10.0,hazard:-5.0}"],
    # between the two: exact on the seven experiments and on 197 of the first 200 generated maps
    # (not 9, 68, 100), with the largest of the three's gaps for the decisions the bar needs on the B family
    "g099x10": ["agent.gamma=0.99", "agent.learning_reward={move_scale:10.0,step_cost:0.0,goal:10.0,hazard:-5.0}"],
    # goal and hazard x10 again, so that the goal is worth more than routes whose energy x 10 passes
    # 10 (the real bodies: 1.35-5.05), with γ 0.999 against the stronger pull towards fewer steps:
    # exact on the seven, 192 of the first 200 generated maps and the three body windows
    "g0999x10_goal100": ["agent.gamma=0.999",
                         "agent.learning_reward={move_scale:10.0,step_cost:0.0,goal:100.0,hazard:-100.0}"],
    # the same ratio of goal to moves without the x10 (values up to 10, as g099x10's, where
    # g0999x10_goal100's reach 100 and diverged in trial p27): the moves as the environment's, goal 10,
    # γ 0.999; exact on the seven, 192 of the first 200 generated maps and the three body windows
    "g0999_goal10": ["agent.gamma=0.999", "agent.learning_reward={move_scale:1.0,step_cost:0.0,goal:10.0,hazard:-5.0}"],
}
REACHED_WEIGHT = 0.01  # the tie-break's weight (module docstring)
TRIAL = "trial.json"
# keys a trial sets itself: a forwarded override of these would be silently replaced
OWN = ("exp", "seed", "collector.total_frames", "record.mode", "progress")  # with or without +/~


def job_overrides(cfg: DictConfig, task: list[str]) -> list[str]:
    """The overrides every job of the trial gets: the trial's own (but ``search.*``), then the
    objective's and the width's."""
    s = cfg.search
    if s.objective not in OBJECTIVES:
        hint = closest(str(s.objective), list(OBJECTIVES))
        raise HopperError(f"search.objective must be one of {', '.join(OBJECTIVES)}, got {s.objective!r}"
                          + (f"; did you mean {hint}?" if hint else ""))
    if int(s.seeds) < 1 or not (list(s.exps) or list(s.generated)):
        raise HopperError(f"a trial needs search.seeds >= 1 and at least one map in search.exps or search.generated, "
                          f"got {s.seeds}, {list(s.exps)} and {list(s.generated)}")
    forwarded = []
    for o in task:
        key = o.split("=", 1)[0]
        name = key.lstrip("+~")
        if name.startswith("search."):
            continue
        if name in OWN:
            raise HopperError(f"{key} is set by the trial (search.exps, search.seeds, search.frames); "
                              f"drop {o!r} from the command line")
        forwarded.append(o)
    width = [] if s.width is None else [f"agent.hidden=[{int(s.width)},{int(s.width)}]"]
    return [*forwarded, *OBJECTIVES[str(s.objective)], *width]


def check_new_trial(trial_dir: Path, task: list[str], sweep: bool, resume: bool = False) -> None:
    """Refuse, before anything is trained, a trial that would overwrite a finished one or, in a
    sweep, repeat one: Optuna's seeded samplers draw the same start-up parameters whenever a study
    is continued (same ``hydra.sweeper.storage``) with the same ``sampler.seed``, which would train
    the same jobs again for no new information. ``resume=true`` on a finished trial trains nothing
    (each job is finished; a changed setting is refused per job, as for any resume) and only
    scores it again, from its jobs' own outputs."""
    if resume and (trial_dir / TRIAL).exists():
        return
    if (trial_dir / TRIAL).exists():
        raise HopperError(f"{trial_dir} already holds a finished trial ({TRIAL}); give this one its own directory")
    if not sweep:
        return
    mine = sorted(task)
    for done in sorted(trial_dir.parent.glob(f"*/{TRIAL}")):
        hydra_overrides = done.parent / ".hydra" / "overrides.yaml"
        if hydra_overrides.is_file() and sorted(yaml.safe_load(hydra_overrides.read_text()) or []) == mine:
            raise HopperError(f"this trial's parameters are those of the finished trial {done.parent.name} in "
                              f"{trial_dir.parent}: a study continued with the same sampler seed repeats its "
                              "trials; continue it with another hydra.sweeper.sampler.seed")


def write_job_config(job_dir: Path, job_cfg: DictConfig, task: list[str]) -> None:
    """The job's ``.hydra/config.yaml`` and ``overrides.yaml``, as ``hopper_rl.run`` leaves them: the
    trial's jobs then read as run directories (``python -m analysis TRIAL/MAP``: figures, Table 3),
    the task being what ``python -m hopper_rl.run`` with it would train. The trial's ``resume`` is
    not a job setting (it is excluded from run names likewise)."""
    hydra_dir = job_dir / ".hydra"
    hydra_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(job_cfg, hydra_dir / "config.yaml")
    OmegaConf.save(OmegaConf.create(without_resume(task)), hydra_dir / "overrides.yaml")


def without_resume(overrides: list[str]) -> list[str]:
    """The overrides but ``resume``: how a trial was run is not one of its settings."""
    return [o for o in overrides if o.split("=", 1)[0] != "resume"]


def score(summaries: list[dict]) -> dict:
    """The trial's score and its parts from its jobs' summaries."""
    n = len(summaries)
    optimal = sum(bool(s["optimal"]) for s in summaries) / n
    reached = sum(bool(s["greedy"]["reached"]) for s in summaries) / n
    return {"score": optimal + REACHED_WEIGHT * reached, "optimal_rate": optimal, "reached_rate": reached,
            "jobs": n}


LATE = 0.25  # late_optimal: the evaluations in the last quarter of a job's frames


def optimal_row(row: dict) -> bool:
    """Whether an ``evals.csv`` row's greedy path is min-energy optimal (reached, energy gap 0)."""
    return row["reached"] == "1" and row["energy_gap"] != "" and abs(float(row["energy_gap"])) < 1e-9


def late_optimal(evals_csv: Path, frames: int, late: float = LATE) -> float | None:
    """The fraction of a job's greedy evaluations after ``(1 - late) * frames`` whose path is
    min-energy optimal (reached, energy gap 0), from its ``evals.csv``; None without one.

    Recorded beside the score, not in it: a path found and lost between evaluations (the
    Fourier candidate on B, experiments/repaired/README.md) scores 0 like a path never found,
    while this fraction tells them apart."""
    if not evals_csv.is_file():
        return None
    return late_optimal_of(list(csv.DictReader(evals_csv.open())), frames, late)


def late_optimal_of(rows: list[dict], frames: int, late: float = LATE) -> float | None:
    """:func:`late_optimal` of ``evals.csv`` rows already read; None without rows that late."""
    rows = [r for r in rows if int(r["frames"]) > (1 - late) * frames]
    if not rows:
        return None
    return sum(map(optimal_row, rows)) / len(rows)


@hydra.main(config_path="../conf", config_name="search", version_base="1.3")
@exit_on_error
def main(cfg: DictConfig) -> float:
    hc = HydraConfig.get()
    trial_dir = Path(hc.runtime.output_dir)
    overrides = job_overrides(cfg, list(hc.overrides.task))
    check_new_trial(trial_dir, list(hc.overrides.task), sweep=hc.mode == RunMode.MULTIRUN,
                    resume=bool(cfg.get("resume", False)))
    s = cfg.search
    from hopper_rl.train.inputs import prepare

    # the maps: each +exp name, then each generated map (+exp=generated terrain.index=i: maps no
    # experiment has, to check a setting on maps it was not tuned on)
    maps = [(str(exp), [f"+exp={exp}"]) for exp in s.exps]
    maps += [(f"generated{int(i)}", ["+exp=generated", f"terrain.index={int(i)}"]) for i in s.generated]
    jobs_cfg = []
    for name, choice in maps:
        for seed in range(int(s.first_seed), int(s.first_seed) + int(s.seeds)):
            job_task = [*choice, f"seed={seed}", *overrides, f"collector.total_frames={int(s.frames)}",
                        "record.mode=off", "progress=false"]
            job_cfg = compose(config_name="config", overrides=job_task)
            jobs_cfg.append((f"{name}/seed{seed}", job_cfg))
            write_job_config(trial_dir / name / f"seed{seed}", job_cfg, job_task)
    import torch

    from hopper_rl.train.engine import Job, TrainingInterrupted, job_status, train_group

    torch.set_num_threads(int(cfg.threads))
    jobs = [Job(c, trial_dir / name, name, prepare(c)) for name, c in jobs_cfg]
    # job_status reads each job's directory first, as every launcher does: resume=true continues the
    # interrupted group from its checkpoints (a finished job is not trained again), and a fresh
    # start where an unfinished run lies is refused instead of overwriting it
    finished = [job_status(j) for j in jobs]
    try:
        trained = iter(train_group([j for j, done in zip(jobs, finished, strict=True) if done is None]))
        summaries = [done if done is not None else next(trained) for done in finished]
    except TrainingInterrupted as exc:  # SIGINT/SIGTERM: each job saved a resumable checkpoint
        print(f"interrupted: {exc}; {continue_hint(hc, trial_dir)}", file=sys.stderr)
        sys.exit(exc.exit_code)
    result = score(summaries)
    late = [late_optimal(trial_dir / name / "evals.csv", int(s.frames)) for name, _ in jobs_cfg]
    known = [v for v in late if v is not None]
    write_json(trial_dir / TRIAL, {
        # the trial's settings: how it was run (resume=true) is not one of them
        **result, "overrides": without_resume(overrides), "frames": int(s.frames),
        "late_optimal_rate": sum(known) / len(known) if known else None,
        "per_job": [{"job": name, "reached": bool(x["greedy"]["reached"]), "optimal": bool(x["optimal"]),
                     "energy": x["greedy"]["energy"], "first_success": x["first_success"], "late_optimal": v}
                    for (name, _), x, v in zip(jobs_cfg, summaries, late, strict=True)]})
    print(f"trial {trial_dir}: score {result['score']:.4f} (min-energy optimal {result['optimal_rate']:.3f}, "
          f"reached {result['reached_rate']:.3f} of {result['jobs']} jobs)", file=sys.stderr)
    return float(result["score"])


if __name__ == "__main__":
    from hopper_rl.cli import run_entry

    run_entry(main)
