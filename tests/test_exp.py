"""The paper's experiments as ``+exp=NAME`` configs: each composes to its section's map, cells,
agent and budget, and the perturbed maps change the paper's cell counts, the same cells every time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers import compose_cfg

from hopper_rl.config import CONFIG_DIR
from hopper_rl.env import make_rewards
from hopper_rl.oracle import solve
from hopper_rl.terrain import make_terrain

# name -> (terrain config, start, goal, perturbed percent); cells from the paper's §4.1-4.2 (its cell centres minus 0.5)
EXPERIMENTS = {
    "discrete": ("hopper_rl.terrain.discrete", [2, 27], [26, 3], 0),
    "discrete_paper": ("hopper_rl.terrain.discrete_paper", [2, 27], [26, 3], 0),  # Fig. 9's character (issue 11)
    "terrainA": ("hopper_rl.terrain.surface_a", [1, 1], [25, 27], 0),
    "terrainB": ("hopper_rl.terrain.surface_b", [4, 27], [23, 3], 0),
    "perturb1pct": ("hopper_rl.terrain.surface_b", [4, 27], [23, 3], 1),
    "perturb2pct": ("hopper_rl.terrain.surface_b", [4, 27], [23, 3], 2),
    "perturb3pct": ("hopper_rl.terrain.surface_b", [4, 27], [23, 3], 3),
    "perturb4pct": ("hopper_rl.terrain.surface_b", [4, 27], [23, 3], 4),
    "perturb": ("hopper_rl.terrain.surface_b", [4, 27], [23, 3], 4),  # one file: terrain.perturb.percent=N
}


def test_every_exp_file_is_listed():
    # body_*: windows on real bodies (issue 14), tested in tests/test_body.py; generated: maps the
    # paper never drew (no fixed start or goal), tested in tests/test_generated_terrain.py
    files = {p.stem for p in (Path(CONFIG_DIR) / "exp").glob("*.yaml") if not p.stem.startswith("body_")}
    assert files - {"generated"} == set(EXPERIMENTS)
    for name in files:
        assert (Path(CONFIG_DIR) / "exp" / f"{name}.yaml").read_text().startswith("# @package _global_")


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_exp_composes_to_the_papers_setting(name):
    target, start, goal, percent = EXPERIMENTS[name]
    cfg = compose_cfg(f"+exp={name}")
    assert cfg.terrain._target_ == target
    assert list(cfg.terrain.start) == start and list(cfg.terrain.goal) == goal
    assert cfg.terrain.perturb.percent == percent
    # the paper's agent and Table 2's hyper-parameters
    a = cfg.agent
    assert (a.name, a.double, a.dueling, cfg.replay.kind) == ("double_dueling", True, True, "prioritized")
    assert (a.gamma, a.lr, a.batch_size, cfg.replay.size, a.eps_init, a.eps_end, a.eps_anneal_steps,
            a.target_update_interval, a.hidden[0], a.optimizer) == (
        0.9, 0.0025, 32, 20000, 1.0, 0.1, 3600, 300, 15, "rmsprop")
    assert cfg.env.num_envs == 1 and cfg.env.start_mode == "fixed"
    # a budget that covers the paper's first successes (110k-180k frames, Table 3)
    assert cfg.collector.total_frames >= 180504


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_exp_goal_is_reachable(name):
    cfg = compose_cfg(f"+exp={name}")
    terrain = make_terrain(cfg.terrain)
    plan = solve(terrain, make_rewards(cfg.env.reward), float(cfg.agent.gamma), str(cfg.env.off_map))
    assert plan.reachable
    if name == "discrete":
        assert plan.min_energy.steps == 48  # §4.1: the paper's optimal path is 48 steps


@pytest.mark.parametrize("percent", [1, 2, 3, 4])
def test_perturbation_changes_the_papers_cell_counts_reproducibly(percent):
    cfg = compose_cfg(f"+exp=perturb{percent}pct")
    base = make_terrain(compose_cfg("+exp=terrainB").terrain)
    a, b = make_terrain(cfg.terrain), make_terrain(cfg.terrain)
    assert len(a.perturbed) == 9 * percent  # 1 % of 900 cells = 9 (§4.2.2)
    assert a.perturbed == b.perturbed and np.array_equal(a.levels, b.levels)  # same seed, same cells
    diff = a.levels - base.levels
    changed = {(int(x), int(y)) for y, x in zip(*np.nonzero(diff), strict=True)}
    assert changed == set(a.perturbed)
    assert set(np.unique(diff[diff != 0])) <= {-1, 1}
    assert a.start not in changed and a.goal not in changed


def test_command_line_agent_wins_over_the_exp_agent():
    # `+exp=... agent=tabular` must give agent=tabular with its own replay (uniform), not the exp's
    cfg = compose_cfg("+exp=perturb4pct", "agent=tabular")
    assert cfg.agent.name == "tabular" and cfg.replay.kind == "uniform" and cfg.env.num_envs > 1
    assert cfg.terrain.perturb.percent == 4
    cfg = compose_cfg("+exp=terrainB", "agent=dqn", "replay=uniform", "collector.total_frames=5000")
    assert (cfg.agent.name, cfg.replay.kind, cfg.collector.total_frames) == ("dqn", "uniform", 5000)
