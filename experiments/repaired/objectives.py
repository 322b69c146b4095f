"""Which objectives have the min-energy route as their exact optimum? (issue 22 §4)

For each candidate (γ, ``agent.learning_reward``) and each of the seven experiments, the oracle's
value iteration on the reward the agent would learn from, and the energy (env.reward's, the scored
one) of its greedy path against the min-energy path. Only the oracle runs here, to choose what a
repaired agent should learn; nothing of it enters training.

    python experiments/repaired/objectives.py [--md experiments/repaired/objectives.md] [--generated 100] \
        [--gap-maps 9 10 22] [--bodies]

``--generated N`` adds a column: on how many of the generated maps ``terrain=generated``
``terrain.index=0..N-1`` (the terrain distribution's held-out test split, 30 x 30: maps no search
tuned on) the objective's optimum is the min-energy route. An objective chosen on the seven
experiments alone can fail elsewhere by construction: the discount's pull towards fewer steps
against the energy saved by a detour depends on the map.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import NamedTuple

import numpy as np
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from hopper_rl.agents.learning import learning_rewards
from hopper_rl.config import CONFIG_DIR, PAPER_EXPERIMENTS
from hopper_rl.env import make_rewards
from hopper_rl.errors import exit_on_error
from hopper_rl.oracle import build_model, min_energy_path, path_energy, value_iteration
from hopper_rl.terrain import make_terrain

EXPS = PAPER_EXPERIMENTS
BODIES = ("body_67P_neck", "body_phobos_stickney", "body_ida")  # --bodies
# (γ, learning reward: move_scale, step_cost, goal, hazard; None = the environment's reward)
OBJECTIVES: list[tuple[float, tuple[float, float, float, float] | None]] = [
    (0.9, None), (0.99, None),
    (0.99, (1, 0, 1, -5)), (0.99, (1, 0, 2, -5)), (0.99, (20, 0.02, 10, -50)), (0.999, (1, 0, 10, -5)),
    (1.0, (1, 0.001, 10, -5)), (1.0, (20, 0.02, 0, -50)), (1.0, (20, 0.02, 10, -40)),
    (1.0, (10, 0.01, 10, -5)), (0.98, (10, 0, 10, -5)), (0.99, (10, 0, 10, -5)), (0.99, (20, 0, 10, -5)),
    (0.995, (10, 0, 10, -5)), (0.999, (10, 0, 10, -5)), (1.0, (10, 0.001, 10, -5)),
    # a larger goal: worth the route on maps whose min energy x 10 approaches the goal of 10
    # (generated 100: 1.6), against a stronger pull towards fewer steps, γ^k x goal
    (0.99, (10, 0, 20, -5)), (0.995, (10, 0, 20, -5)), (0.999, (10, 0, 20, -5)), (0.999, (10, 0, 50, -5)),
    # goal and hazard x10 again: worth more than the real bodies' routes (Ida's min energy 5.05 is 50.5
    # x 10, beyond a hazard of -5 or -50)
    (0.995, (10, 0, 100, -100)), (0.999, (10, 0, 100, -100)),
]


class Task(NamedTuple):
    """A map as the objectives are scored on it (:func:`scored`)."""

    terrain: object
    rewards: object
    off_map: str
    env_model: object
    minimum: float  # the min-energy path's energy
    env_values: np.ndarray  # γ = 1 on the environment's reward: goal minus the minimum energy from each state


def scored(cfg) -> Task:
    """A map as the objectives are scored on it, built once per map (a generated map's draw asks the
    oracle about each start/goal pair, and every objective's gaps need the environment's values)."""
    terrain, rewards, off_map = make_terrain(cfg.terrain), make_rewards(cfg.env.reward), str(cfg.env.off_map)
    env_model = build_model(terrain, rewards, off_map)
    return Task(terrain, rewards, off_map, env_model, min_energy_path(env_model).energy,
                value_iteration(env_model, 1.0).v)


def learned_model(task: Task, spec):
    """The model of what the agent learns from on ``task``: ``spec`` = (move_scale, step_cost, goal,
    hazard) of ``agent.learning_reward``, or None for the environment's reward."""
    agent = OmegaConf.create({"learning_reward": None if spec is None else dict(
        zip(("move_scale", "step_cost", "goal", "hazard"), map(float, spec), strict=True))})
    return build_model(task.terrain, learning_rewards(task.rewards, agent) or task.rewards, task.off_map)


def excess_energy(task: Task, gamma: float, spec) -> float | None:
    """Energy of the exact optimum's greedy path above the minimum on ``task``; None if it does not
    reach the goal."""
    path = value_iteration(learned_model(task, spec), gamma).path
    energy = None if path is None else path_energy(task.env_model, path)
    return None if energy is None else round(energy - task.minimum, 9)


def objective_row(gamma: float, spec, cells: list[str]) -> str:
    """One table row: γ, the learning reward (`env`: the environment's) and the cells."""
    label = "env" if spec is None else "{" + ", ".join(f"{v:g}" for v in spec) + "}"
    return f"| {gamma:g} | {label} | " + " | ".join(cells) + " |"


def excess_cell(excess: float | None) -> str:
    return "—" if excess is None else f"{excess:g}"


def generated_cell(excess: list[float | None]) -> str:
    """The generated-maps cell: on how many maps the optimum is the min-energy route, then the first
    eight that are not (``*``: its optimum never sets out, the discounted goal being worth less than
    the route's cost; :func:`excess_energy`'s None)."""
    missed = [f"{i}{'*' if x is None else ''}" for i, x in enumerate(excess) if x != 0]
    listed = f" (not: {', '.join(missed[:8])}{' ...' if len(missed) > 8 else ''})" if missed else ""
    return f"{len(excess) - len(missed)}{listed}"


# the learnable side of the choice: the x10 objectives that are exact on the seven experiments, all
# with the moves x10, so their gaps are in the same units (γ, learning reward); the rows with a goal
# of 20 or 100 show what a larger goal does to them
GAP_OBJECTIVES = [(0.98, (10, 0, 10, -5)), (0.99, (10, 0, 10, -5)), (0.995, (10, 0, 10, -5)),
                  (0.999, (10, 0, 10, -5)), (1.0, (10, 0.01, 10, -5)),
                  (0.995, (10, 0, 20, -5)), (0.999, (10, 0, 20, -5)),
                  (0.995, (10, 0, 100, -100)), (0.999, (10, 0, 100, -100))]


def route_gaps(task: Task, gamma: float, spec) -> dict[str, float] | None:
    """The decision gaps along the objective's own optimal route on ``task``: V*(s) minus the best
    Q*(s, ·) of a wrong action, what a learner's errors must stay under for its greedy path to follow
    the route (experiments/mechanism/README.md). Two readings of "wrong", each as the route's
    smallest gap and the gap at its start:

    - ``any``: every action the objective does not rank best (ties within 1e-9 count as best). It
      also counts choices the bar does not care about (a roll before a walk or after it: the same
      energy, the roll's cost discounted once more, a gap of (1 - γ) x the roll's cost).
    - ``bar``: an action after which the objective's own optimal policy does not take the rover to
      the goal at the minimum energy without passing s again (a greedy path that took it would loop
      or pay more): the decisions the bar needs.

    None if the route does not reach the goal."""
    terrain, env_model, best_env = task.terrain, task.env_model, task.env_values
    solution = value_iteration(learned_model(task, spec), gamma)
    if solution.path is None:
        return None
    goal, policy = terrain.index(terrain.goal), solution.q.argmax(axis=1)

    def fails(origin: int, a: int) -> bool:
        """Whether action a at origin, then the objective's policy, loops or misses the minimum energy."""
        s, total, seen = origin, env_model.reward[origin, a], {origin}
        while not env_model.terminal[s, a]:
            s = int(env_model.next_state[s, a])
            if s in seen:
                return True
            seen.add(s)
            a = int(policy[s])
            total += env_model.reward[s, a]
        return int(env_model.next_state[s, a]) != goal or total < best_env[origin] - 1e-9

    gaps: dict[str, list[float]] = {"any": [], "bar": []}
    for cell in solution.path[:-1]:
        s = terrain.index(cell)
        q = solution.q[s]
        for kind, wrong in (("any", q < q.max() - 1e-9),
                            ("bar", np.array([fails(s, a) for a in range(len(q))]))):
            gaps[kind].append(float(q.max() - q[wrong].max()) if wrong.any() else float("inf"))
    return {**{f"{k}_min": min(v) for k, v in gaps.items()}, **{f"{k}_start": v[0] for k, v in gaps.items()}}


def gap_table(tasks: list[Task], names: list[str]) -> list[str]:
    lines = ["", "## Decision gaps along each objective's optimal route", "",
             "The other side of the choice (`route_gaps`; learning-reward units, moves ×10 in all of "
             "these, so the rows compare). Per map: the smallest gap along the objective's own optimal route / "
             "the gap at its start, V*(s) minus the best Q* of a wrong action, with two readings of wrong: "
             "**any** action not ranked best (it also counts choices the bar does not care about, such as a "
             "roll before a walk or after it), and **bar**: an action after which the objective's own optimal "
             "policy loops or reaches the goal at more than the minimum energy. `inf`: no such action there; "
             "0: the objective prefers a dearer route (it is not exact on that map).", ""]
    cells = [[route_gaps(task, gamma, spec) for task in tasks] for gamma, spec in GAP_OBJECTIVES]
    for kind in ("any", "bar"):
        lines += [f"**{kind}**:", "", "| γ | learning reward | " + " | ".join(names) + " |",
                  "|---|---|" + "---|" * len(names)]
        for (gamma, spec), row in zip(GAP_OBJECTIVES, cells, strict=True):
            lines.append(objective_row(gamma, spec, [
                "—" if c is None else f"{c[kind + '_min']:.3g} / {c[kind + '_start']:.3g}" for c in row]))
            print(lines[-1], flush=True)
        lines.append("")
    return lines


@exit_on_error
def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--md", type=Path, default=Path(__file__).resolve().parent / "objectives.md")
    ap.add_argument("--generated", type=int, default=0, metavar="N", help="also count generated maps 0..N-1")
    ap.add_argument("--gap-maps", type=int, nargs="*", default=[], metavar="I",
                    help="generated maps to add to the decision-gap table beside the seven experiments")
    ap.add_argument("--bodies", action="store_true",
                    help="also score the real small-body experiments (their shape models: make bodies)")
    args = ap.parse_args(argv)
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        tasks = [scored(compose(config_name="config", overrides=[f"+exp={e}"])) for e in EXPS]
        generated = [scored(compose(config_name="config", overrides=["+exp=generated", f"terrain.index={i}"]))
                     for i in range(args.generated)]
        # first, so that missing shape models stop the run before the long tables, not after
        bodies = [scored(compose(config_name="config", overrides=[f"+exp={b}"])) for b in BODIES] if args.bodies else []
    extra = f" | generated (exact of {args.generated})" if generated else ""
    lines = ["# Energy of the exact optimum's greedy path above the minimum (generated by `objectives.py`)", "",
             "Per objective (γ, `agent.learning_reward` = move_scale, step_cost, goal, hazard; `env`: the "
             "environment's reward) and experiment: the oracle's value iteration on what the agent would learn "
             "from, its greedy path's energy (env.reward's) minus the min-energy path's; `—`: it does not reach "
             "the goal. 0 everywhere: the objective's optimum is the min-energy route on all seven."
             + (" Last column: on how many of the generated maps `+exp=generated terrain.index=0.."
                f"{args.generated - 1}` (30 x 30, the terrain distribution's test split, never tuned on) "
                "it is (the first that are not, "
                "in brackets; `*`: its optimum does not go to the goal at all, the discounted goal being worth "
                "less than the route's learning-reward cost)." if generated else ""), "",
             "| γ | learning reward | " + " | ".join(EXPS) + extra + " |",
             "|---|---|" + "---|" * (len(EXPS) + bool(generated))]
    for gamma, spec in OBJECTIVES:
        row = [excess_cell(excess_energy(task, gamma, spec)) for task in tasks]
        if generated:
            row.append(generated_cell([excess_energy(task, gamma, spec) for task in generated]))
        lines.append(objective_row(gamma, spec, row))
        print(lines[-1], flush=True)
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        gap_maps = [generated[i] if i < len(generated) else scored(compose(
            config_name="config", overrides=["+exp=generated", f"terrain.index={i}"])) for i in args.gap_maps]
    lines += gap_table(tasks + gap_maps, [*EXPS, *(f"generated{i}" for i in args.gap_maps)])
    if bodies:
        lines += body_table(bodies)
    args.md.write_text("\n".join(lines) + "\n")


def body_table(tasks: list[Task]) -> list[str]:
    """The objectives on the real small-body windows (``tasks``: :data:`BODIES` scored; their shape
    models come from ``make bodies``): routes whose energy x the move scale rivals the goal, where an
    objective whose optimum never sets out (or prefers a hazard) fails however well it is learned."""
    lines = ["", "## The real small bodies", "",
             "The same check on the three windows of real shape models (`+exp=body_*`, `make bodies`); the header "
             "gives each one's min energy. `—`: the objective's optimum does not go to the goal (staying put, or "
             "ending in a hazard, is worth more to it than the route).", "",
             "| γ | learning reward | " + " | ".join(f"{b.removeprefix('body_')} (E {t.minimum:g})"
                                                   for b, t in zip(BODIES, tasks, strict=True)) + " |",
             "|---|---|" + "---|" * len(BODIES)]
    for gamma, spec in OBJECTIVES:
        lines.append(objective_row(gamma, spec, [excess_cell(excess_energy(task, gamma, spec)) for task in tasks]))
        print(lines[-1], flush=True)
    return lines


if __name__ == "__main__":
    main()
