"""Issue 12: the terrain-carrying observation, the terrain distribution, the VIN planner, its
pre-training, evaluate on maps of any size, bad planner checkpoints, the closed loop on a wrong map,
warm start, and the evaluation recording."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from conftest import run_module
from helpers import DATA, compose_cfg
from torchrl.envs import check_env_specs

from hopper_rl.agents.networks import QTable
from hopper_rl.agents.planner import (
    EDGE_CODES,
    FORMAT,
    KINDS,
    VINPlanner,
    edge_codes,
    load_planner,
)
from hopper_rl.agents.warm_start import PRETRAINED, warm_start
from hopper_rl.closed_loop import compare, run_episode, sense
from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.env.observations import map_observation
from hopper_rl.env.rules import Rewards
from hopper_rl.errors import HopperError
from hopper_rl.oracle import build_model, min_energy_path
from hopper_rl.oracle.replan import cost_to_go, goal_reachable
from hopper_rl.terrain import Terrain, from_file
from hopper_rl.terrain.distribution import Distribution, fingerprint, paper_fingerprints

# The rules' move kind per edge code (level difference -3..3, then off the map): what a trained
# edge model must have learned. Written out here, independently of the rules module.
RULE_KINDS = ["hazard", "hazard", "roll", "walk", "hop", "hazard", "hazard", "blocked"]


class RulesPlanner(VINPlanner):
    """The VIN with the rules' kinds in place of the learned edge model: isolates the value
    iteration module, which must then be exact."""

    def kind_logits(self, obs: torch.Tensor) -> torch.Tensor:
        table = torch.tensor([KINDS.index(k) for k in RULE_KINDS])
        onehot = torch.nn.functional.one_hot(table[edge_codes(obs)], len(KINDS))
        return 50.0 * onehot.permute(0, 1, 4, 2, 3).float()


def random_terrain(rng: np.random.Generator, h: int, w: int) -> Terrain:
    while True:
        levels = rng.integers(-1, 2, size=(h, w)).cumsum(axis=1) // 2
        s, g = rng.integers(0, h * w, size=2)
        if s == g:
            continue
        t = Terrain(levels, (int(s % w), int(s // w)), (int(g % w), int(g // w)))
        if goal_reachable(t):
            return t


# -- the map observation ----------------------------------------------------------------------
def test_map_observation_content_on_a_hand_made_map():
    levels = np.array([[0, 1, 3], [2, 0, -1]])  # 3 wide, 2 high
    obs = map_observation(levels, (1, 0), (2, 1))  # rover at x=1, y=0 (level 1); target x=2, y=1
    assert obs.shape == (4, 4, 5) and obs.dtype == np.float32
    assert obs[0, 1:-1, 1:-1].tolist() == [[-1, 0, 2], [1, -1, -2]]  # relative to the rover's level
    assert obs[0, 0].tolist() == [0] * 5 and obs[0, :, 0].tolist() == [0] * 4
    off = np.ones((4, 5))
    off[1:-1, 1:-1] = 0
    assert obs[1].tolist() == off.tolist()
    assert np.argwhere(obs[2]).tolist() == [[1, 2]]  # padded (row, col) of cell [1, 0]
    assert np.argwhere(obs[3]).tolist() == [[2, 3]]  # padded (row, col) of cell [2, 1]


def test_env_map_observation_spec_and_steps():
    t = Terrain(np.array([[0, 1, 3], [2, 0, -1]]), (0, 1), (2, 0))
    env = HopperEnv(t, num_envs=2, observation="map")
    assert env.observation_spec["observation"].shape == (2, 4, 4, 5)
    check_env_specs(env)
    td = env.reset()
    expected = map_observation(t.levels, (0, 1), (2, 0))
    assert torch.equal(td["observation"][0], torch.as_tensor(expected))
    td["action"] = torch.tensor([0, 3])  # up: onto [0, 0] (roll); right: onto [1, 1] (roll)
    out = env.step(td)["next"]
    assert torch.equal(out["observation"][0], torch.as_tensor(map_observation(t.levels, (0, 0), (2, 0))))
    assert torch.equal(out["observation"][1], torch.as_tensor(map_observation(t.levels, (1, 1), (2, 0))))


# -- the terrain distribution -----------------------------------------------------------------
def test_distribution_test_split_disjoint_from_training_and_reachable():
    dist = Distribution(seed=3)
    test = dist.split("test", 12, goal_reachable)
    test_prints = {fingerprint(t.levels) for t in test}
    train = dist.split("train", 30, goal_reachable)  # disjoint seed streams, even before exclusion
    assert not test_prints & {fingerprint(t.levels) for t in train}
    assert not paper_fingerprints() & {fingerprint(t.levels) for t in train}
    for t in test + train:
        assert 16 <= t.height <= 40 and 16 <= t.width <= 40
        best = min_energy_path(build_model(t))  # the oracle: the goal is reachable
        assert best is not None and abs(t.start[0] - t.goal[0]) + abs(t.start[1] - t.goal[1]) >= 8
    assert any(t.height != t.width for t in test)
    families = {t.name.split("-")[0] for t in train}
    assert families == {"discrete", "hills", "craters", "terraces", "canyons", "walls"}
    again = dist.split("test", 3, goal_reachable)  # seeded: the same tasks again
    assert [(fingerprint(t.levels), t.start, t.goal) for t in again] == [
        (fingerprint(t.levels), t.start, t.goal) for t in test[:3]]
    # a map in the exclusion set is redrawn
    first = dist.draw("train", 0, goal_reachable)
    redrawn = dist.draw("train", 0, goal_reachable, exclude={fingerprint(first.levels)})
    assert fingerprint(redrawn.levels) != fingerprint(first.levels)


def test_cost_to_go_is_the_oracle_from_every_cell():
    rng = np.random.default_rng(1)
    for _ in range(6):
        t = random_terrain(rng, int(rng.integers(5, 12)), int(rng.integers(5, 12)))
        ctg = cost_to_go(build_model(t))
        for s in rng.choice(t.levels.size, size=8, replace=False):
            cell = t.cell(int(s))
            if cell == t.goal:
                continue
            best = min_energy_path(build_model(Terrain(t.levels, cell, t.goal)))
            if best is None:
                assert not ctg.reachable[s]
            else:
                assert ctg.energy[s] == pytest.approx(best.energy, abs=1e-9) and ctg.steps[s] == best.steps


# -- the planner --------------------------------------------------------------------------------
@pytest.mark.parametrize("off_map", ["blocked", "hazard"])
def test_value_iteration_module_is_exact_with_the_rules(off_map):
    rng = np.random.default_rng(2)
    rewards = Rewards(walk=-0.01, roll=-0.05, hop=-0.3)
    planner = RulesPlanner(rewards=rewards, off_map=off_map)
    for _ in range(5):
        t = random_terrain(rng, int(rng.integers(4, 15)), int(rng.integers(4, 15)))
        ctg = cost_to_go(build_model(t, rewards, off_map))
        plan = planner.plan(torch.as_tensor(map_observation(t.levels, t.start, t.goal))[None])
        energy = plan.energy[0, 1:-1, 1:-1].reshape(-1).numpy()
        np.testing.assert_allclose(np.where(ctg.reachable, energy, -1), np.where(ctg.reachable, ctg.energy, -1),
                                   atol=1e-9)
        assert np.all(np.isinf(energy[~ctg.reachable]))
        steps = plan.steps[0, 1:-1, 1:-1].reshape(-1).numpy()
        assert np.array_equal(steps[ctg.reachable], ctg.steps[ctg.reachable])


def test_committed_planner_has_learned_the_rules():
    planner, ckpt = load_planner(PRETRAINED)
    assert ckpt["format"] == FORMAT and PRETRAINED.stat().st_size < 5_000_000
    with torch.no_grad():
        kinds = planner.edge(torch.eye(EDGE_CODES)[:, :, None, None])[:, :, 0, 0].argmax(dim=1)
    assert [KINDS[k] for k in kinds] == RULE_KINDS


def test_pretrain_learns_the_edge_model_from_the_oracle(tmp_path):
    from hopper_rl.pretrain import pretrain

    cfg = compose_cfg("train.steps=40", "train.batch_size=4", "train.new_maps_per_step=2", "train.memory=64",
                      "train.eval_every=40", "train.eval_maps=4", "terrains.min_side=8", "terrains.max_side=12",
                      "terrains.min_distance=4", "test_sets.mixed.count=4", "test_sets.square30.count=2",
                      "test_sets.square30.height=14", "test_sets.square30.width=14", "test_sets.square40.count=2",
                      "test_sets.square40.height=10", "test_sets.square40.width=17", config_name="pretrain")
    summary = pretrain(cfg, tmp_path)
    planner, _ = load_planner(tmp_path / "checkpoint.pt")
    with torch.no_grad():
        kinds = planner.edge(torch.eye(EDGE_CODES)[:, :, None, None])[:, :, 0, 0].argmax(dim=1)
    assert [KINDS[k] for k in kinds] == RULE_KINDS
    assert all(s["exact"] == 1.0 for s in summary["test"].values())
    rows = (tmp_path / "history.csv").read_text().splitlines()
    assert rows[0].startswith("step,maps_seen") and len(rows) == 3  # step 0 and step 40


# -- evaluate ------------------------------------------------------------------------------------
def test_evaluate_pretrained_on_a_file_map_of_another_size(tmp_path):
    levels = np.zeros((9, 13), dtype=int)  # 13 wide, 9 high: no training map was this size
    levels[:, 6] = 3  # a wall ...
    levels[7, 6] = 1  # ... crossed by hopping up one level and rolling down
    levels[2:5, 9:11] = -1
    path = tmp_path / "map.csv"
    path.write_text("\n".join(",".join(map(str, row)) for row in levels) + "\n")
    common = ["checkpoint=pretrained", "terrain=file", f"terrain.path={path}", "terrain.start=[0,0]",
              "terrain.goal=[12,0]"]
    res = run_module("hopper_rl.evaluate", *common, f"recording={tmp_path / 'eval.rrd'}")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["size"] == [13, 9] and out["optimal"] and out["greedy"]["reached"]
    assert out["greedy"]["energy"] == pytest.approx(0.15) == out["oracle"]["min_energy"]
    assert out["greedy"]["steps"] == out["oracle"]["min_energy_steps"] == 12 + 2 * 7
    assert (tmp_path / "eval.rrd").stat().st_size > 0
    # the rewards come from the command line (in-process here: the same function main calls): a
    # dear hop is still paid once, and the roll now costs 0.3
    from hopper_rl.evaluate import evaluate

    cfg = compose_cfg(*common, "env.reward.roll=-0.3", "env.reward.hop=-0.5", config_name="evaluate")
    out = evaluate(cfg, True)
    assert out["optimal"] and out["greedy"]["energy"] == pytest.approx(0.8)


def _bad(tmp_path, name, obj):
    p = tmp_path / name
    torch.save(obj, p)
    return p


def test_bad_planner_checkpoints_are_refused_with_one_line(tmp_path):
    good = torch.load(PRETRAINED, weights_only=True)
    weights = dict(good["weights"])
    nan = {k: v.clone() for k, v in weights.items()}
    next(iter(nan.values())).fill_(float("nan"))
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(PRETRAINED.read_bytes()[:500])
    cases = {
        corrupt: "not a readable checkpoint",
        _bad(tmp_path, "foreign.pt", {"format": "something/else"}): "not a hopper_rl planner checkpoint",
        _bad(tmp_path, "noarch.pt", {"format": FORMAT, "weights": weights}): "lacks its architecture",
        _bad(tmp_path, "arch.pt", {**good, "architecture": {"arch": "vin", "hidden": 7}}): "do not match",
        _bad(tmp_path, "unknown.pt", {**good, "architecture": {"arch": "transformer"}}): "planner.arch",
        _bad(tmp_path, "nan.pt", {**good, "weights": nan}): "NaN",
        tmp_path / "missing.pt": "not found",
    }
    for path, message in cases.items():
        with pytest.raises(HopperError, match=message):
            load_planner(path)
    res = run_module("hopper_rl.evaluate", f"checkpoint={tmp_path / 'arch.pt'}", "terrain=B")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and res.stderr.startswith("error: ")
    assert "Traceback" not in res.stderr


# -- closed loop -----------------------------------------------------------------------------------
def test_sense_copies_the_true_cells_within_the_radius():
    true = np.arange(25).reshape(5, 5)
    belief = np.zeros((5, 5), dtype=int)
    assert sense(belief, true, (2, 2), 1.0)
    assert np.argwhere(belief != 0).tolist() == [[1, 2], [2, 1], [2, 2], [2, 3], [3, 2]]
    assert not sense(belief, true, (2, 2), 1.0)  # nothing new there


def test_closed_loop_on_a_map_whose_error_is_known():
    believed = np.zeros((5, 7), dtype=int)  # the rover believes flat ground ...
    true_levels = believed.copy()
    true_levels[:, 3] = 3  # ... but a wall stands across it,
    true_levels[0, 3] = 1  # with one crossing: hop up, roll down (0.15)
    true = Terrain(true_levels, (0, 2), (6, 2))
    planner, _ = load_planner(PRETRAINED)
    from hopper_rl.closed_loop import network_policy

    policy = network_policy(planner, Rewards(), "blocked")
    out = compare(believed, true, 1.0, Rewards(), "blocked", policy)
    assert out["true_optimum"] == pytest.approx(0.15)
    a, b, c = out["open_loop"], out["replan"], out["policy"]
    assert not a["reached"] and a["end"] == "hazard" and a["path"][-1] == [3, 2]  # straight into the wall
    assert b["reached"] and b["energy"] == pytest.approx(0.15) and b["replans"] >= 1
    assert c["reached"] and c["energy"] == pytest.approx(0.15)
    # with the true map believed, every controller walks the oracle's own path
    ep = run_episode("open_loop", true_levels, true, 1.0, Rewards())
    assert ep.reached and ep.path == min_energy_path(build_model(true)).path


# -- warm start and the recording -------------------------------------------------------------------
def test_warm_start_fills_a_q_table_with_the_optimum():
    cfg = compose_cfg("agent=tabular", "terrain=file", f"terrain.path={DATA / 'detour6.csv'}",
                      "terrain.start=[0,5]", "terrain.goal=[0,0]")
    terrain = from_file(str(DATA / "detour6.csv"), (0, 5), (0, 0))
    qnet = QTable(terrain.levels.size, -1000.0)
    assert warm_start(qnet, "pretrained", terrain, cfg.agent, cfg.env).startswith("planner")
    env = HopperEnv(terrain, observation="index")
    from hopper_rl.train.evaluation import greedy_rollout

    greedy = greedy_rollout(qnet.q.detach(), env, 1.0)
    best = min_energy_path(build_model(terrain))
    assert greedy.path == best.path
    with pytest.raises(HopperError, match="Q table"):
        warm_start(torch.nn.Linear(8, 4), "pretrained", terrain, cfg.agent, cfg.env)


def test_recording_holds_map_path_and_value_per_step(tmp_path):
    from hopper_rl.record.planner_recording import record_rollout
    from hopper_rl.record.readback import component_values, row_counts

    t = Terrain(np.array([[0, 0, 0], [3, 3, 0], [0, 0, 0]]), (0, 0), (0, 2))
    planner, _ = load_planner(PRETRAINED)
    best = min_energy_path(build_model(t))
    believed = [t.levels * 0] * 2 + [t.levels] * (len(best.path) - 2)
    out = record_rollout(tmp_path / "r.rrd", planner, t, best.path, Rewards(), "blocked", best.path, believed)
    counts = row_counts(out)
    n = len(best.path)
    for entity in ("/map/path", "/map/believed", "/value", "/map/rover", "/map/contradicted"):
        assert counts[entity] == n, entity
    assert counts["/map/true"] == 1
    strips = component_values(out, "map/path", "LineStrips2D:strips", timeline="step")
    assert len(strips[-1][1][0]) == n  # the last step shows the whole path
    crosses = component_values(out, "map/contradicted", "LineStrips2D:strips", timeline="step")
    assert len(crosses[0][1]) == 2 * 2 and len(crosses[-1][1]) == 0  # two wrong cells, two strokes each


def test_closed_loop_entry_refuses_bad_settings():
    from hopper_rl.closed_loop import main_impl

    for override, message in (("sense_radius=0", "sense_radius"), ("episodes=0", "episodes"),
                              ("checkpoint=/nonexistent.pt", "not found")):
        with pytest.raises(HopperError, match=message):
            main_impl(compose_cfg(override, config_name="closed_loop"))


@pytest.mark.parametrize(("override", "message"), [
    ("planner.arch=transformer", "planner.arch"), ("train.steps=0", "train:"),
    ("terrains.min_side=50", "min_side"), ("terrains.families=[moon]", "families"),
])
def test_pretrain_refuses_bad_settings_before_any_work(tmp_path, override, message):
    from hopper_rl.pretrain import pretrain

    with pytest.raises(HopperError, match=message):
        pretrain(compose_cfg(override, config_name="pretrain"), tmp_path)
    assert not list(tmp_path.iterdir())  # nothing written
