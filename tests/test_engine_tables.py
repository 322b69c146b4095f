"""The engine's settings beyond the paper's agent: Q tables (``agent=tabular``: learning reward,
duplicate weights, the fixed-point stop), several rovers per agent, several steps per batch, the
stopping rules per agent of a group, and the greedy-path cap."""

from __future__ import annotations

import csv
import json
from collections import Counter

import pytest
import torch
from helpers import TINY, compose_cfg
from tensordict import TensorDict
from test_vectorized import TIMING, _jobs, _results, _store_random_transitions
from torchrl.objectives import DQNLoss

from hopper_rl.agents import make_actor, make_loss, make_optimizer, make_qnet
from hopper_rl.agents.group import StackedQTable
from hopper_rl.agents.learning import duplicate_weights, learning_reward_table
from hopper_rl.env import make_env
from hopper_rl.errors import HopperError
from hopper_rl.record import readback
from hopper_rl.train.engine import Learners, Rovers, job_status, train, train_group
from hopper_rl.train.inputs import prepare

FAST = ("agent=tabular", "collector.total_frames=200000", "eval.every_frames=2048", "agent.learning_starts=256",
        "agent.batch_size=256")


def test_stacked_tables_are_k_q_tables_and_round_trip():
    tables = [make_qnet(compose_cfg("agent=tabular").agent, 1, num_states=n) for n in (6, 9, 4)]
    with torch.no_grad():
        for k, t in enumerate(tables):
            t.q.copy_(torch.randn(t.q.shape, generator=torch.Generator().manual_seed(k)))
    stacked = StackedQTable(tables)
    cells = torch.tensor([[[5.0], [0.0]], [[8.0], [3.0]], [[1.0], [3.0]]])  # [K, B, 1] index observations
    out = stacked(cells)
    for k, t in enumerate(tables):
        assert torch.equal(out[k], t(cells[k]))
        copy_ = make_qnet(compose_cfg("agent=tabular").agent, 1, num_states=t.q.shape[0])
        copy_.load_state_dict(stacked.state_dict_of(k))  # the checkpoint format loads into make_qnet
        assert torch.equal(copy_.q, t.q)
    assert torch.equal(stacked.flat_from([stacked.state_dict_of(k) for k in range(3)]), stacked.flat.detach())


def _copies_weights(move: list[int]) -> list[float]:
    """1 / (copies of each move in one agent's minibatch), counted independently of the engine."""
    copies = Counter(move)
    return [1.0 / copies[m] for m in move]


def test_batched_duplicate_weights_are_each_agents_own_counts():
    gen = torch.Generator().manual_seed(0)
    move = torch.randint(0, 10, (3, 40), generator=gen)  # few moves: many duplicates
    weight = duplicate_weights(move)
    for k in range(3):
        assert weight[k].tolist() == pytest.approx(_copies_weights(move[k].tolist()))


def test_one_table_update_is_torchrls_dqnloss_with_the_duplicate_weights(tmp_path):
    # Three agents' Q tables with agent=tabular's learning reward, summed L2 loss, SGD and duplicate
    # weights: one engine update, redone per agent with TorchRL's DQNLoss on the agent's own
    # QTable and the duplicate weights counted independently: same loss, same new table.
    jobs = _jobs(tmp_path, [0, 1, 2], "agent=tabular", "agent.target_update_interval=1000", "agent.batch_size=64")
    rovers = Rovers(jobs)
    ln = Learners(jobs, rovers)
    gen = torch.Generator().manual_seed(3)
    _store_random_transitions(ln, rovers, 300, gen)
    for _ in range(3):
        ln.learn(torch.rand(3, ln.batch_size, generator=gen), None)
    uniform = torch.rand(3, ln.batch_size, generator=gen)
    _, rows, _ = ln.replay.sample_from(uniform)
    batch = ln.fields.view(rows)
    before = [ln.net.state_dict_of(k) for k in range(3)]
    targets = [ln.net.state_dict_of(k, ln.loss.target.flat) for k in range(3)]
    assert not torch.equal(ln.loss.target.flat, ln.net.flat.detach())
    loss_before = ln.loss_sum.clone()
    ln.learn(uniform, None)
    a = jobs[0].cfg.agent
    learning = learning_reward_table(rovers.envs[0], a)
    for k in range(3):
        table = make_qnet(a, 1, num_states=36)
        table.load_state_dict(before[k])
        actor = make_actor(table, make_env(jobs[k].cfg.env, jobs[k].inputs.terrain).action_spec_unbatched)
        loss_fn, _ = make_loss(a, actor)
        assert type(loss_fn) is DQNLoss
        loss_fn.target_value_network_params.get(("module", "0", "module", "q")).data.copy_(targets[k]["q"])
        optim = make_optimizer(a, loss_fn)
        cell = batch["obs"][k, :, 0].long()
        # the stored reward is the learning reward of the move (agent.learning_reward), not the env's
        assert torch.equal(batch["reward"][k], learning[cell, batch["action"][k]])
        ended = batch["discount"][k][:, None] == 0
        td = TensorDict({
            "observation": batch["obs"][k], "action": batch["action"][k],
            "priority_weight": torch.tensor(_copies_weights((cell * 4 + batch["action"][k]).tolist())),
            "next": {"observation": batch["next_obs"][k], "reward": batch["reward"][k][:, None],
                     "terminated": ended, "done": ended},
        }, [ln.batch_size])
        loss = loss_fn(td)["loss"]
        assert float(loss.detach()) == pytest.approx(float(ln.loss_sum[k] - loss_before[k]), rel=1e-5)
        optim.zero_grad()
        loss.backward()
        optim.step()
        assert torch.allclose(table.q, ln.net.state_dict_of(k)["q"], atol=1e-5)


def test_fast_agent_in_the_engine_stops_at_the_min_energy_optimum(tmp_path):
    # agent=tabular on the 6 x 6 detour map: the fixed-point rule stops it once the table is a Bellman
    # fixed point over every move that could matter, and its greedy path is the oracle's optimum.
    cfg = compose_cfg(*TINY, *FAST)
    summary = train(cfg, tmp_path, "fast", prepare(cfg))
    assert summary["stopped_early"] and summary["frames"] < 200000
    assert summary["stop_rule"] == "fixed_point" and summary["fixed_point"]["covered"]
    assert summary["fixed_point"]["residual"] <= float(cfg.eval.value_tol)
    assert summary["optimal"] and summary["gaps"]["energy"] == 0
    assert summary["frames"] % 256 == 0  # 256 rovers: frames come in steps of 256
    assert json.loads((tmp_path / "summary.json").read_text())["frames"] == summary["frames"]
    with (tmp_path / "evals.csv").open() as f:
        evals = list(csv.DictReader(f))
    assert int(evals[-1]["frames"]) == summary["frames"] and evals[-1]["reached"] == "1"


def test_several_rovers_and_steps_per_batch_count_frames_and_updates_exactly(tmp_path):
    # N = 3 rovers, T = 2 steps per batch: a batch is 6 frames; 100 batches in 600 frames. The memory
    # holds 6 b transitions after batch b, so learning (one update per batch) starts at batch 34
    # (204 >= learning_starts 200): 67 updates. Every episode ends on a step (frames in 3s).
    over = ("env.num_envs=3", "collector.steps_per_batch=2", "collector.total_frames=600", "eval.every_frames=60",
            "agent.learning_starts=200", "agent.batch_size=32")
    cfg = compose_cfg(*TINY, *over)
    s = train(cfg, tmp_path, "n3", prepare(cfg))
    assert s["frames"] == 600 and s["updates"] == 67
    with (tmp_path / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert rows and all(int(r["frames"]) % 3 == 0 for r in rows)
    assert sum(int(r["steps"]) for r in rows) <= 600
    # the episodes are the three rovers': together they cannot have taken more steps than frames
    frames_at = [int(r["frames"]) for r in rows]
    assert frames_at == sorted(frames_at)
    with (tmp_path / "evals.csv").open() as f:
        assert [int(r["frames"]) for r in csv.DictReader(f)] == list(range(60, 601, 60))


def test_a_stopped_agent_leaves_its_companions_results_unchanged(tmp_path):
    # eval.stop_when_stable per agent in a group: agent 0's results are bit-identical whether its
    # companion (another seed) stops early or not at all, and a stopped agent's outputs end at its stop.
    # agent=tabular before its sweeps and aimed exploration, which stop all four agents at one evaluation
    over = (*FAST, "agent.explore=uniform", "agent.value_sweeps=0", "eval.stop_rule=stable", "eval.stop_when_stable=2",
            "eval.every_frames=512",
            "collector.total_frames=30720")
    first = _results(_jobs(tmp_path / "a", [0, 1], *over))
    second = _results(_jobs(tmp_path / "b", [0, 4], *over))
    assert first[0] == second[0]
    stopped = [s for s, _, _ in [*first.values(), *second.values()] if s["stopped_early"]]
    assert stopped, "no agent stopped: the test needs a stable greedy path"
    for results in (first, second):
        for s, episodes, evals in results.values():
            assert int(evals[-1]["frames"]) == s["frames"]
            assert all(int(r["frames"]) <= s["frames"] for r in episodes)
            assert s["stopped_early"] == (s["frames"] < 30720)


def test_greedy_path_cap_and_fixed_point_refusals(tmp_path):
    cfg = compose_cfg(*TINY, "eval.max_steps=2", "collector.total_frames=300", "eval.every_frames=300")
    train(cfg, tmp_path / "cap", "cap", prepare(cfg))
    with (tmp_path / "cap" / "evals.csv").open() as f:
        assert all(int(r["steps"]) <= 2 for r in csv.DictReader(f))
    slippery = compose_cfg(*TINY, *FAST, "env.slip=0.1")
    with pytest.raises(HopperError, match=r"fixed_point needs deterministic moves \(env.slip=0\)"):
        train(slippery, tmp_path / "slip", "slip", prepare(slippery))


def test_a_group_with_a_stopped_agent_resumes_the_rest(tmp_path, monkeypatch):
    # A kill after a periodic checkpoint taken once one agent had stopped: that agent is finished
    # (its summary stays, it is not trained again), the others continue from their checkpoints to
    # the end (as a smaller group: equal in distribution, not bit for bit; docs/engine.md).
    import shutil

    from hopper_rl.train import engine

    # agent=tabular before its sweeps and aimed exploration, which stop all four agents at one evaluation
    over = (*FAST, "agent.explore=uniform", "agent.value_sweeps=0", "eval.stop_rule=stable", "eval.stop_when_stable=2",
            "eval.every_frames=512",
            "collector.total_frames=30720", "checkpoint.every_frames=1024")
    kept: dict = {}
    original = engine._GroupRun.checkpoint

    def keep(self, status, k=None, summary=None):
        original(self, status, k, summary)
        if status == "periodic" and any(log.summary for log in self.logs) and not kept:
            for log in self.logs:
                if log.summary is None:
                    shutil.copy(log.job.run_dir / "checkpoint.pt", log.job.run_dir / "periodic.pt")
                    kept[log.job.run_dir] = self.frames
    monkeypatch.setattr(engine._GroupRun, "checkpoint", keep)
    jobs = _jobs(tmp_path, [0, 1, 2, 3], *over)
    summaries = train_group(jobs)
    monkeypatch.setattr(engine._GroupRun, "checkpoint", original)
    stopped = [k for k, s in enumerate(summaries) if s["stopped_early"] and jobs[k].run_dir not in kept]
    assert kept and stopped, "the test needs an agent that stopped before another's periodic checkpoint"
    for j in jobs:
        if j.run_dir in kept:
            shutil.copy(j.run_dir / "periodic.pt", j.run_dir / "checkpoint.pt")
            (j.run_dir / "summary.json").unlink()
    again = _jobs(tmp_path, [0, 1, 2, 3], *over, "resume=true")
    status = [job_status(j) for j in again]
    assert [s is None for s in status] == [j.run_dir in kept for j in jobs]
    for k in stopped:
        assert {n: v for n, v in status[k].items() if n not in TIMING} == {
            n: v for n, v in summaries[k].items() if n not in TIMING}
    rest = train_group([j for j, s in zip(again, status, strict=True) if s is None])
    for s in rest:
        assert s["resumes"] == 1 and (s["frames"] == 30720 or s["stopped_early"])
        assert s["frames"] > min(kept.values())


def test_aimed_exploration_picks_untried_actions_uniformly_and_falls_back_to_any():
    from hopper_rl.train.engine import aimed_actions, uniform_actions

    untried = torch.tensor([[[False, True, False, True],     # two untried: 1 and 3
                             [False, False, False, False],   # none: the uniform move
                             [False, False, True, False]]])  # one: always it
    grid = torch.linspace(0, 0.999, 8)
    for u in grid:
        uniform = torch.full((1, 3), float(u))
        got = aimed_actions(untried, uniform, uniform_actions(uniform))[0].tolist()
        assert got == [1 if u < 0.5 else 3, int(uniform_actions(uniform)[0, 1]), 2]


def test_aimed_starts_pick_only_wanted_cells_and_never_the_goal(tmp_path):
    jobs = _jobs(tmp_path, [0, 1], "env.start_mode=random", "env.num_envs=64")
    rovers = Rovers(jobs)
    cells = int(rovers.sizes[0])
    goal = int(rovers.goal_local[0, 0])
    uniform = torch.rand(2, 64, generator=torch.Generator().manual_seed(0))
    wanted = torch.zeros(2 * cells, dtype=torch.bool)
    wanted[[3, goal, cells + 7, cells + 11]] = True  # agent 0: cell 3 (and its goal); agent 1: 7 and 11
    starts = rovers.draw_start(uniform, wanted)
    assert set(starts[0].tolist()) == {3}
    assert set(starts[1].tolist()) == {cells + 7, cells + 11}  # both drawn, from agent 1's own cells
    # an agent with no wanted cell draws as without, and without `wanted` nothing changes
    wanted[: cells] = False
    assert torch.equal(rovers.draw_start(uniform, wanted)[0], rovers.draw_start(uniform)[0])
    fixed = Rovers(_jobs(tmp_path, [0], "env.num_envs=4"))
    assert torch.equal(fixed.draw_start(uniform[:1, :4], torch.ones(cells, dtype=torch.bool)), fixed.start.expand(1, 4))


@pytest.mark.parametrize(("overrides", "says"), [
    (("agent.value_sweeps=5",), "agent.value_sweeps backs up a Q table: it needs agent.table=true"),
    (("agent=tabular", "agent.value_sweeps=-1"), "agent.value_sweeps must be >= 0, got -1"),
    (("agent=tabular", "agent.explore=untired"), "agent.explore"),
])
def test_sweeps_and_aimed_exploration_refuse_bad_settings_in_one_line(overrides, says):
    from hopper_rl.train.inputs import validate

    with pytest.raises(HopperError, match=says) as err:
        validate(compose_cfg(*TINY, *overrides))
    assert "\n" not in str(err.value)


def test_value_sweeps_need_deterministic_moves(tmp_path):
    cfg = compose_cfg(*TINY, "agent=tabular", "eval.stop_rule=stable", "env.slip=0.1")
    with pytest.raises(HopperError, match=r"agent.value_sweeps needs deterministic moves \(env.slip=0\)"):
        train(cfg, tmp_path / "slip", "slip", prepare(cfg))


def test_recorded_trajectories_of_episodes_cut_at_the_step_limit_are_their_paths(tmp_path):
    # every episode ends at env.max_steps = 3 moves or at the goal, and every one is recorded
    # (record.trajectory_every=1): each trajectory read back from the file is that episode's
    # steps + 1 cells, 4-neighbours in turn (the rover's path is kept for max_steps + 1 cells)
    cfg = compose_cfg(*TINY, "record.mode=save", "record.trajectory_every=1", "env.max_steps=3",
                      "collector.total_frames=60", "agent.learning_starts=20", "eval.every_frames=60")
    train(cfg, tmp_path)
    with (tmp_path / "episodes.csv").open(newline="") as f:
        episodes = {int(r["episode"]): int(r["steps"]) for r in csv.DictReader(f)}
    assert max(episodes.values()) == 3 and len(episodes) >= 15
    traj = readback.component_values(tmp_path / "recording.rrd", "map/trajectory", "LineStrips2D:strips", "episode")
    assert sorted(t for t, _ in traj) == sorted(episodes)
    for episode, (strip,) in traj:
        cells = readback.cells_of(strip)
        assert len(cells) == episodes[episode] + 1 and cells[0] != (0, 0), (episode, cells)
        assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) <= 1 for a, b in zip(cells, cells[1:], strict=False)), cells
