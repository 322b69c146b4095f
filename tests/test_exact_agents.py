"""Exact values for the pieces that decide every learning result, computed by hand (issue 15).

Each test pins one piece to numbers worked out in its comments, so a changed sign, mask, index,
schedule or exponent fails here rather than only slowing learning down somewhere else:
HardUpdate's copy schedule, the TD targets (DQN and Double DQN) of a hand-built episode with a
terminated and a truncated row, its accumulated Qtarget, prioritized replay's priorities and
importance weights on TorchRL's buffer, β annealing, the converged-episode indicator and the
stopping rule, agent=tabular's learning reward and its duplicate weights on a non-square map.
The engine's loss (``GroupDQNLoss``, a group of one here) is pinned beside TorchRL's ``DQNLoss``,
its single-agent reference. (The engine's own learning step is tested in ``test_vectorized.py``.)
"""

from __future__ import annotations

import copy
import math
import re

import numpy as np
import pytest
import torch
from helpers import TINY, compose_cfg
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import Categorical
from torchrl.data.replay_buffers.samplers import PrioritizedSampler

from hopper_rl.agents import anneal_beta, discounts, is_prioritized, make_actor, make_loss, make_qnet, make_replay
from hopper_rl.agents.group import GroupDQNLoss, StackedQNet, StackedQTable
from hopper_rl.agents.learning import duplicate_weights, learning_reward_table
from hopper_rl.agents.networks import QTable
from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.env.rules import Rewards
from hopper_rl.errors import HopperError
from hopper_rl.terrain import Terrain
from hopper_rl.train.evaluation import greedy_q_table, greedy_rollout
from hopper_rl.train.inputs import prepare
from hopper_rl.train.metrics import Convergence

SPEC = Categorical(4, shape=(), dtype=torch.int64)


def _agent(name: str, **changes):
    agent = compose_cfg(f"agent={name}").agent
    if changes:  # as a config built by hand (a notebook's, an old checkpoint's): untyped, so the
        agent = OmegaConf.create(OmegaConf.to_container(agent))  # factories' own refusals are reached
    for k, v in changes.items():
        agent[k] = v
    return agent


def _pairs(loss) -> list[tuple[torch.Tensor, torch.Tensor]]:
    online = loss.value_network_params.flatten_keys()
    target = loss.target_value_network_params.flatten_keys()
    assert sorted(online.keys()) == sorted(target.keys())
    return [(online[k], target[k]) for k in sorted(online.keys())]


# ---------------------------------------------------------------------------------------------
# HardUpdate: the target equals the online net exactly at calls K, 2K, ... and not in between
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("engine", [False, True], ids=["DQNLoss", "GroupDQNLoss"])
@pytest.mark.parametrize("interval", [1, 3, 4])
def test_hard_update_copies_exactly_at_multiples_of_k(interval, engine):
    a = _agent("dqn", target_update_interval=interval)
    torch.manual_seed(0)
    qnet = StackedQNet([make_qnet(a, 3)], "relu") if engine else torch.nn.Linear(3, 4)
    net = make_actor(qnet, SPEC)
    loss, updater = make_loss(a, net, qnet if engine else None)
    x = torch.randn(1, 5, 3)
    copied: list[torch.Tensor] | None = None
    for call in range(1, 3 * interval + 3):
        with torch.no_grad():  # the online net moves before every learning step
            for p in net.parameters():
                p.add_(0.125)
        before = [t.clone() for _, t in _pairs(loss)]
        updater.step()
        pairs = _pairs(loss)
        if engine:  # the engine's target net computes with the loss's target tensors, copied or not
            ((_, target),) = pairs
            reference = copy.deepcopy(qnet)
            with torch.no_grad():
                reference.flat.copy_(target)
                assert torch.equal(loss.target(x), reference(x))
        if call % interval == 0:
            assert all(torch.equal(o, t) for o, t in pairs), f"call {call}: no copy"
            copied = [t.clone() for _, t in pairs]
        else:
            # in between: the online net has moved on, the target is the last copy, unchanged
            assert all(not torch.equal(o, t) for o, t in pairs), f"call {call}: copied off schedule"
            assert all(torch.equal(b, t) for b, (_, t) in zip(before, pairs, strict=True)), call
            if copied is not None:
                assert all(torch.equal(c, t) for c, (_, t) in zip(copied, pairs, strict=True)), call


# ---------------------------------------------------------------------------------------------
# TD targets of a hand-built episode with a terminated and a truncated row
# ---------------------------------------------------------------------------------------------
# A Q table over 4 states (the observation is the state index); γ = 0.5.
Q_ONLINE = [[1, 2, 3, 4], [4, 0, 0, 0], [0, 5, 0, 1], [2, 2, 9, 0]]
Q_TARGET = [[0, 1, 0, 7], [3, 8, 0, 0], [6, 0, 2, 0], [1, 0, 0, 4]]
GAMMA = 0.5
# (s, a, r, s', terminated, truncated): an episode 0 -> 1 -> 2 -> 3 cut by the step cap (truncated:
# it must bootstrap), then a one-step episode 3 -> 0 that terminates (no bootstrap).
ROWS = [(0, 3, -1.0, 1, False, False), (1, 0, -2.0, 2, False, False), (2, 1, -3.0, 3, False, True),
        (3, 2, -4.0, 0, True, False)]
# DQN:    y = r + γ (1 - term) max_a Q_target(s', a)
#   row 1: -1 + 0.5 * max(3, 8, 0, 0) = 3;  row 2: -2 + 0.5 * 6 = 1;  row 3: -3 + 0.5 * 4 = -1 (truncated)
#   row 4: -4 (terminated; bootstrapping would give -4 + 0.5 * 7 = -0.5)
# Double: a* = argmax_a Q_online(s', a), y = r + γ (1 - term) Q_target(s', a*)
#   row 1: a* = 0 -> -1 + 0.5 * 3 = 0.5;  row 2: a* = 1 -> -2 + 0;  row 3: a* = 2 -> -3 + 0;  row 4: -4
Y = {False: [3.0, 1.0, -1.0, -4.0], True: [0.5, -2.0, -3.0, -4.0]}
Q_SA = [4.0, 4.0, 5.0, 9.0]  # Q_online(s, a) of the four rows


def _table_loss(double: bool, engine: bool = False):
    """A Q-table loss with the tables above: TorchRL's DQNLoss on a QTable, or the engine's
    GroupDQNLoss on a group of one (StackedQTable: its target is one flat [cells * 4] tensor)."""
    table = QTable(4)
    with torch.no_grad():
        table.q.copy_(torch.tensor(Q_ONLINE, dtype=torch.float32))
    qnet = StackedQTable([table]) if engine else table
    a = _agent("dqn", double=double, gamma=GAMMA, target_update_interval=1000)
    loss, updater = make_loss(a, make_actor(qnet, SPEC), qnet if engine else None)
    ((_, target),) = _pairs(loss)
    with torch.no_grad():
        target.copy_(torch.tensor(Q_TARGET, dtype=torch.float32).reshape(target.shape))
    return qnet, loss, updater


def _engine_td_target(loss: GroupDQNLoss, b: TensorDict) -> torch.Tensor:
    """The engine's TD targets of transitions ``b`` (any batch shape): its discount
    (``agents.discounts``, as the replay rows store it) and ``GroupDQNLoss.td_target``, K = 1."""
    shape = b.batch_size
    flat = b.reshape(-1)
    discount = discounts(GAMMA, flat["next", "terminated"].squeeze(-1))
    y = loss.td_target(flat["next", "reward"].squeeze(-1)[None], flat["next", "observation"][None], discount[None])
    return y[0].reshape(shape)


def _transitions() -> TensorDict:
    s, a, r, s2, term, trunc = (list(c) for c in zip(*ROWS, strict=True))
    flag = lambda v: torch.tensor(v).unsqueeze(-1)  # noqa: E731
    return TensorDict({
        "observation": torch.tensor(s, dtype=torch.float32).unsqueeze(-1), "action": torch.tensor(a),
        "next": {"observation": torch.tensor(s2, dtype=torch.float32).unsqueeze(-1),
                 "reward": torch.tensor(r).unsqueeze(-1), "terminated": flag(term), "truncated": flag(trunc),
                 "done": flag([x or y for x, y in zip(term, trunc, strict=True)])},
    }, batch_size=[len(ROWS)])


@pytest.mark.parametrize("engine", [False, True], ids=["DQNLoss", "GroupDQNLoss"])
@pytest.mark.parametrize("double", [False, True], ids=["dqn", "double"])
def test_td_targets_of_a_hand_built_episode(double, engine):
    qnet, loss, _ = _table_loss(double, engine)
    b = _transitions()
    if engine:  # the targets the engine learns from and accumulates as Qtarget
        assert _engine_td_target(loss, b).tolist() == Y[double]
        b = b.unsqueeze(0)  # a group of one: [K = 1, B]
    # The loss agrees row by row: its td_error is (Q(s, a) - y)^2, so it masks terminated rows
    # and bootstraps truncated ones too; its (mean L2) loss is their mean.
    out = loss(b)
    expected = [(q - t) ** 2 for q, t in zip(Q_SA, Y[double], strict=True)]
    assert b["td_error"].reshape(-1).tolist() == pytest.approx(expected, abs=1e-5)
    assert float(out["loss"]) == pytest.approx(sum(expected) / 4)


def test_accumulated_qtarget_of_hand_built_episodes(tmp_path):
    # Two rovers, three steps, through the engine's own episode bookkeeping (_GroupRun.track, as its
    # loop calls it). Rover 0 runs the truncated episode (rows 1-3); rover 1 runs the terminated one
    # (row 4) and then starts rows 1-2 of a new episode that is still running.
    from hopper_rl.train import engine
    from hopper_rl.train.interrupt import StopOnSignal
    from hopper_rl.train.metrics import read_episode_rows

    qnet, loss, _ = _table_loss(double=False, engine=True)
    b = _transitions()
    order = torch.tensor([[0, 1, 2], [3, 0, 1]])
    reward = b["next", "reward"].squeeze(-1)[order]
    y = _engine_td_target(loss, b[order])
    assert y.tolist() == [[3.0, 1.0, -1.0], [-4.0, 3.0, 1.0]]
    done = torch.tensor([[False, False, True], [True, False, False]])
    success = torch.tensor([[False, False, False], [True, False, False]])

    cfg = compose_cfg(*TINY, "env.num_envs=2", "record.mode=off")
    jobs = [engine.Job(cfg, tmp_path, "hand", prepare(cfg))]
    rovers = engine.Rovers(jobs)
    learners = engine.Learners(jobs, rovers)
    logs = engine._open_logs(jobs)
    run = engine._GroupRun(jobs, rovers, learners, logs, StopOnSignal())
    start = rovers.state.clone()
    learners.eps[:] = 0.25

    def step(t_reward, t_y, t_success, t_done, frames, loss_sum, updates):
        """One engine step's bookkeeping, as _GroupRun.run does it: count, track, restart the done."""
        run.frames = frames
        learners.loss_sum[:], learners.updates = loss_sum, updates
        rovers.steps += 1
        nxt = rovers.state + 1  # any next cells: the bookkeeping does not read them
        if run.track(t_reward[None], t_y[None], nxt, t_success[None], t_done[None]):
            rovers.restart(nxt, t_done[None], torch.zeros(1, 2))
        else:
            rovers.state = nxt

    for t, frames in enumerate([2, 4, 6]):
        step(reward[:, t], y[:, t], success[:, t], done[:, t], frames, 6.0, 3)
    # rover 1's new episode so far: two steps, return -3, Qtarget 3 + 1; rover 0 starts afresh
    assert rovers.steps[0].tolist() == [0, 2] and run.ret[0].tolist() == [0.0, -3.0]
    assert run.qtarget[0].tolist() == [0.0, 4.0] and torch.equal(rovers.state[0, 0], start[0, 0])
    # next: rover 1 ends (truncated) after one more step, its loss averaged over the learning steps
    # since its episode began (marks 6.0 and 3 when it started)
    step(torch.tensor([0.0, -1.0]), torch.tensor([0.0, 0.5]), torch.tensor([False, False]),
         torch.tensor([False, True]), 8, 10.0, 5)
    # an episode with no learning step in it has no loss (NaN), not a division by zero
    step(torch.tensor([0.0, -1.0]), torch.tensor([0.0, 0.0]), torch.tensor([False, False]),
         torch.tensor([False, True]), 10, 10.0, 5)
    for log in logs:
        log.close()
    rows = read_episode_rows(tmp_path / "episodes.csv")
    assert [{k: v for k, v in r.items() if k != "seconds"} for r in rows[:3]] == [
        {"episode": 1, "frames": 2, "steps": 1, "return": -4.0, "success": 1, "epsilon": 0.25, "loss": 2.0,
         "qtarget": -4.0},
        {"episode": 2, "frames": 6, "steps": 3, "return": -6.0, "success": 0, "epsilon": 0.25, "loss": 2.0,
         "qtarget": 3.0},
        {"episode": 3, "frames": 8, "steps": 3, "return": -4.0, "success": 0, "epsilon": 0.25, "loss": 2.0,
         "qtarget": 4.5}]  # (10 - 6) / (5 - 3)
    assert len(rows) == 4 and rows[3]["steps"] == 1 and math.isnan(rows[3]["loss"])


def test_optimizer_choice_and_refusal():
    from hopper_rl.agents import make_optimizer

    qnet = StackedQTable([QTable(4)])
    loss, _ = make_loss(_agent("dqn"), make_actor(qnet, SPEC), qnet)
    opt = make_optimizer(_agent("dqn"), loss)
    assert type(opt).__name__ == "RMSprop" and opt.param_groups[0]["lr"] == 0.0025
    assert type(make_optimizer(_agent("tabular"), loss)).__name__ == "SGD"
    choices = r"\['adam', 'rmsprop', 'rmsprop_tf1', 'sgd'\]"
    with pytest.raises(HopperError, match=rf"^agent.optimizer must be one of {choices}, got 'lbfgs"):
        make_optimizer(_agent("dqn", optimizer="lbfgs"), loss)


def test_engine_td_targets_follow_the_loss_target_tensors_in_place():
    # HardUpdate and a resume write the loss's target parameters in place; the engine's target net
    # must read them at once (no copy to refresh), and after they are replaced, once rebound.
    _, loss, _ = _table_loss(double=False, engine=True)
    ((_, target),) = _pairs(loss)
    obs, reward, discount = torch.tensor([[[1.0]]]), torch.tensor([[0.0]]), torch.tensor([[GAMMA]])
    assert loss.td_target(reward, obs, discount).tolist() == [[4.0]]  # 0.5 * max(3, 8, 0, 0)
    with torch.no_grad():
        target.fill_(2.0)
    assert loss.td_target(reward, obs, discount).tolist() == [[1.0]]  # 0.5 * 2
    state = loss.target_value_network_params.state_dict()
    loss.target_value_network_params.load_state_dict({k: torch.full_like(v, -6.0) for k, v in state.items()})
    loss.bind_target()
    assert loss.td_target(reward, obs, discount).tolist() == [[-3.0]]


# ---------------------------------------------------------------------------------------------
# Prioritized replay on TorchRL's sum tree: priorities (|Q(s,a) - y| + eps)^alpha, weights, β
# ---------------------------------------------------------------------------------------------
def _weights_by_index(rb, n: int = 256) -> dict[int, float]:
    """The importance weight of each index in a sample (one value per index)."""
    batch = rb.sample(n)
    out: dict[int, float] = {}
    for i, w in zip(batch["index"].tolist(), batch["priority_weight"].tolist(), strict=True):
        out.setdefault(i, w)
        assert out[i] == pytest.approx(w, rel=1e-6)
    return out


@pytest.mark.parametrize("engine", [False, True], ids=["DQNLoss", "GroupDQNLoss"])
def test_priorities_after_a_learning_step_are_abs_td_error_plus_eps_to_alpha(engine):
    cfg = compose_cfg("replay=prioritized").replay
    alpha, eps = float(cfg.alpha), float(cfg.eps)
    qnet, loss, _ = _table_loss(double=False, engine=engine)
    rb = make_replay(cfg, batch_size=4, seed=0)  # TorchRL's PrioritizedSampler, the reference
    b = _transitions()
    rb.extend(b)
    # one learning step's bookkeeping: DQNLoss writes (Q(s,a) - y)^2; the priority is |TD error|
    sample = b.clone()
    sample.set("index", torch.arange(4))
    batch = sample.unsqueeze(0) if engine else sample  # the engine's loss takes [K = 1, B]
    loss(batch)
    sample.set("td_error", batch.get("td_error").reshape(4, 1).sqrt())
    rb.update_tensordict_priority(sample)
    # |Q(s,a) - y| = 1, 3, 6, 13 (Q_SA - Y[dqn]); with β = 1 TorchRL's weight is p_min / p_i
    prio = [(d + eps) ** alpha for d in (1.0, 3.0, 6.0, 13.0)]
    rb.sampler.beta = 1.0
    weights = _weights_by_index(rb)
    assert set(weights) == {0, 1, 2, 3}
    for i, w in weights.items():
        assert w == pytest.approx(min(prio) / prio[i], rel=1e-5), i
    # sampling follows the priorities: index 3 (priority 13^0.6 of 1 + 3^0.6 + 6^0.6 + 13^0.6) most
    counts = np.bincount(rb.sample(4000)["index"].numpy(), minlength=4)
    assert counts.argmax() == 3 and counts.argmin() == 0


@pytest.mark.parametrize("frames,horizon,expected", [
    (0, None, 0.4), (500, None, 0.7), (1000, None, 1.0), (3000, None, 1.0),
    (100, 200, 0.7), (50, 200, 0.55), (400, 200, 1.0), (0, 1, 0.4), (1, 1, 1.0),  # a one-frame horizon
])
def test_beta_annealing_start_middle_end(frames, horizon, expected):
    cfg = compose_cfg("replay=prioritized", f"replay.beta_anneal_frames={'null' if horizon is None else horizon}")
    assert (cfg.replay.beta, cfg.replay.beta_end) == (0.4, 1.0)
    rb = make_replay(cfg.replay, batch_size=8, seed=0)
    rb.extend(TensorDict({"observation": torch.zeros(4, 1)}, batch_size=[4]))
    rb.update_priority(torch.arange(4), torch.tensor([1.0, 2.0, 4.0, 8.0]))
    assert anneal_beta(rb, cfg.replay, frames, total_frames=1000) == pytest.approx(expected)
    assert rb.sampler.beta == pytest.approx(expected)
    # the importance weights use it: (p_i / p_min)^-β with p = (priority + eps)^alpha
    alpha, eps = float(cfg.replay.alpha), float(cfg.replay.eps)
    p = [(v + eps) ** alpha for v in (1.0, 2.0, 4.0, 8.0)]
    for i, w in _weights_by_index(rb).items():
        assert w == pytest.approx((p[i] / p[0]) ** -expected, rel=1e-5), i


# ---------------------------------------------------------------------------------------------
# Converged episode and the stopping rule, on synthetic evaluation sequences
# ---------------------------------------------------------------------------------------------
P1, P2 = [(0, 0), (1, 0)], [(0, 0), (0, 1), (1, 1)]
INF = math.inf


def _evals(*rows: tuple) -> Convergence:
    c = Convergence()
    for episode, path, reached, change in rows:
        c.add({"episode": episode, "path": path, "reached": reached, "value_change": change})
    return c


# (evaluations as (episode, path, reached, value change), stable_for, converged_episode,
#  settled_for(0.001))
CONVERGENCE_TABLE = {
    "no evaluation": ((), 0, None, 0),
    "one, reaching": (((5, P1, True, INF),), 1, 5, 0),
    "one, not reaching": (((5, P1, False, INF),), 0, None, 0),
    "changed, then stable twice": (((5, P1, True, INF), (9, P2, True, 0.0), (12, P2, True, 0.0)), 2, 9, 2),
    "stable path, last not reaching": (((5, P1, True, INF), (9, P2, False, 0.0)), 0, None, 0),
    "back to an earlier path": (((5, P1, True, INF), (9, P2, True, 0.0), (12, P1, True, 0.0)), 1, 12, 1),
    "same path from the start": (((3, P1, True, INF), (6, P1, True, 0.5), (9, P1, True, 0.0)), 3, 3, 1),
    "values still moving": (((3, P1, True, INF), (6, P1, True, 0.0), (9, P1, True, 0.002)), 3, 3, 0),
    "on the tolerance counts": (((3, P2, True, 0.0), (6, P1, True, 0.001), (9, P1, True, 0.0)), 2, 6, 2),
    "settled run of four": (((1, P2, True, 0.0), (2, P1, True, 0.3), (3, P1, True, 0.0), (4, P1, True, 0.0),
                             (5, P1, True, 0.0005), (6, P1, True, 0.0)), 5, 2, 4),
}


@pytest.mark.parametrize("case", list(CONVERGENCE_TABLE))
def test_converged_episode_and_stopping_rule(case):
    rows, stable, converged, settled = CONVERGENCE_TABLE[case]
    c = _evals(*rows)
    assert c.stable_for() == stable
    assert c.converged_episode() == converged
    assert c.settled_for(0.001) == settled
    assert c.settled_for(None) == stable  # without a value tolerance the path alone decides


# ---------------------------------------------------------------------------------------------
# agent=tabular's learning reward and duplicate weights on non-square maps (an x/y swap must fail)
# ---------------------------------------------------------------------------------------------
# levels[y][x], H = 2 rows, W = 3 columns; goal (2, 1)
LEVELS = np.array([[0, 0, 1],
                   [-1, 3, 0]])
W = -0.02  # 20 * 0 - 0.02: a walk or a blocked move
R = -1.02  # 20 * -0.05 - 0.02: a roll
H = -2.02  # 20 * -0.1 - 0.02: a hop
X = -1000.0  # hazard
# per cell (x, y) and action (up, down, left, right); entering the goal adds the goal reward 0
LEARNING = {
    (0, 0): [W, R, W, W],  # up off, down to (0,1) -1, left off, right walk
    (1, 0): [W, X, W, H],  # down to level 3, right to level 1
    (2, 0): [W, R, R, W],  # down rolls into the goal: -1.02 + 0 (the env's goal would give +8.98)
    (0, 1): [H, W, W, X],
    (1, 1): [X, W, X, X],  # level 3 among 0, -1, 0
    (2, 1): [H, W, X, W],
}


def _small_env() -> HopperEnv:
    return HopperEnv(Terrain(LEVELS, (0, 0), (2, 1)), rewards=Rewards())


def test_fast_learning_reward_on_a_non_square_map():
    agent = compose_cfg("agent=tabular").agent
    spec = agent.learning_reward
    assert (spec.move_scale, spec.step_cost, spec.goal, spec.hazard) == (20.0, 0.02, 0.0, -1000.0)
    env = _small_env()
    table = learning_reward_table(env, agent)  # [cells, 4], cells in row-major order: y * 3 + x
    assert table.shape == (6, 4) and table.dtype == torch.float32
    for (x, y), rewards in LEARNING.items():
        assert table[y * 3 + x].tolist() == pytest.approx(rewards), (x, y)
    # the environment's reward is left for the metrics (the engine stores the table's in the rows)
    assert not torch.equal(torch.as_tensor(env.table.reward, dtype=torch.float32), table)


def test_fast_learning_reward_follows_the_env_off_map_and_cost_scale():
    agent = compose_cfg("agent=tabular").agent
    scale = np.array([[1.0, 3.0, 1.0], [1.0, 1.0, 1.0]])
    env = HopperEnv(Terrain(LEVELS, (0, 0), (2, 1), cost_scale=scale), rewards=Rewards(), off_map="hazard")
    table = learning_reward_table(env, agent)
    # The cell factor scales the whole learning move reward (step cost included): from (0, 0) up
    # (off the map: a hazard here), right (a walk into a cell of factor 3: (20 * 0 - 0.02) * (1 + 3) / 2),
    # down (a roll, factor 1); from (1, 0) right (a hop: (20 * -0.1 - 0.02) * (3 + 1) / 2)
    got = [table[0, UP], table[0, RIGHT], table[0, DOWN], table[1, RIGHT]]
    assert [float(v) for v in got] == pytest.approx([-1000.0, -0.04, -1.02, -4.04])


def test_paper_agents_learn_from_the_environment_reward():
    assert learning_reward_table(_small_env(), compose_cfg("agent=double_dueling").agent) is None


def test_duplicate_weights_count_copies_of_a_move_within_each_agent():
    # The moves (cell * 4 + action) of two agents' minibatches. Agent 0: move 4 (cell 1, up) twice,
    # 19 (cell 4, right) three times, 16 (cell 4, up) and 1 (cell 0, down) once. Agent 1 holds the
    # same move numbers on its own map: they are not copies of agent 0's.
    move = torch.tensor([[4, 16, 4, 19, 19, 19, 1, 0],
                         [4, 4, 4, 4, 16, 19, 0, 0]])
    weight = duplicate_weights(move)
    assert weight.shape == (2, 8)
    assert weight[0].tolist() == pytest.approx([0.5, 1.0, 0.5, 1 / 3, 1 / 3, 1 / 3, 1.0, 1.0])
    assert weight[1].tolist() == pytest.approx([0.25, 0.25, 0.25, 0.25, 1.0, 1.0, 0.5, 0.5])
    # agent 1 alone: the same weights (agent 0's moves never count as its copies)
    assert torch.equal(duplicate_weights(move[1:])[0], weight[1])


def test_fast_agent_weights_reach_the_loss():
    # A summed L2 loss on a Q table with weights 1/k: k copies of one (cell, action) move it as
    # far as one copy would. Q = 0 everywhere, target net 0, reward r: loss = sum_i w_i r_i^2.
    qnet = StackedQTable([QTable(6)])
    a = copy.deepcopy(compose_cfg("agent=tabular").agent)
    loss, _ = make_loss(a, make_actor(qnet, SPEC), qnet)
    n = 3
    obs, action = torch.zeros(1, n, 1), torch.zeros(1, n, dtype=torch.int64)
    weight = duplicate_weights(action * 0 + 2)  # three copies of one move
    total, per_agent, _, _ = loss.terms(obs, action, torch.full((1, n), -2.0), torch.ones(1, n, 1),
                                        torch.zeros(1, n), weight)
    assert float(total) == pytest.approx(4.0) and per_agent.tolist() == pytest.approx([4.0])  # 3 * (1/3) * 2^2


# ---------------------------------------------------------------------------------------------
# Greedy evaluation: the path argmax-Q takes, scored with the environment's rewards
# ---------------------------------------------------------------------------------------------
UP, DOWN, LEFT, RIGHT = range(4)


def _greedy(policy: dict[tuple[int, int], int], gamma: float = 0.5, max_steps: int | None = None):
    env = HopperEnv(Terrain(LEVELS, (0, 0), (2, 1)), rewards=Rewards(), observation="index")
    table = QTable(6)
    with torch.no_grad():
        for (x, y), a in policy.items():
            table.q[y * 3 + x, a] = 1.0  # every other action stays at 0
    return greedy_rollout(greedy_q_table(table, env), env, gamma, max_steps)


@pytest.mark.parametrize("case,policy,max_steps,expected", [
    # walk, hop, roll into the goal: energy 0.1 + 0.05; return 0 + 0.5 (-0.1) + 0.25 (-0.05 + 10)
    ("goal", {(0, 0): RIGHT, (1, 0): RIGHT, (2, 0): DOWN}, None,
     ([(0, 0), (1, 0), (2, 0), (2, 1)], True, 0.15, 3, 2.4375)),
    ("loop", {(0, 0): RIGHT, (1, 0): LEFT}, None, ([(0, 0), (1, 0), (0, 0)], False, None, 2, 0.0)),
    # a loop that does not pass the start again: (1, 0) is seen twice; 0 + 0.5 (-0.1) + 0.25 (-0.05)
    ("loop past the start", {(0, 0): RIGHT, (1, 0): RIGHT, (2, 0): LEFT}, None,
     ([(0, 0), (1, 0), (2, 0), (1, 0)], False, None, 3, -0.0625)),
    ("blocked", {(0, 0): UP}, None, ([(0, 0), (0, 0)], False, None, 1, 0.0)),
    ("hazard", {(0, 0): RIGHT, (1, 0): DOWN}, None, ([(0, 0), (1, 0), (1, 1)], False, None, 2, -2.5)),
    ("step cap", {(0, 0): RIGHT, (1, 0): RIGHT, (2, 0): DOWN}, 2, ([(0, 0), (1, 0), (2, 0)], False, None, 2, -0.05)),
    ("roll then hop", {(0, 0): DOWN, (0, 1): UP}, None, ([(0, 0), (0, 1), (0, 0)], False, None, 2, -0.1)),
])
def test_greedy_rollout_exact(case, policy, max_steps, expected):
    g = _greedy(policy, max_steps=max_steps)
    path, reached, energy, steps, ret = expected
    assert (g.path, g.reached, g.energy, g.steps) == (path, reached, energy, steps)
    assert g.discounted_return == pytest.approx(ret)
    assert g.to_json()["path"] == [list(c) for c in path]


def test_greedy_rollout_energy_of_a_walk_is_plus_zero():
    env = HopperEnv(Terrain(LEVELS, (0, 0), (1, 0)), rewards=Rewards(), observation="index")
    table = QTable(6)
    with torch.no_grad():
        table.q[0, RIGHT] = 1.0
    g = greedy_rollout(greedy_q_table(table, env), env, gamma=0.9)
    assert g.reached and g.path == [(0, 0), (1, 0)] and g.energy == 0.0
    assert math.copysign(1.0, g.energy) == 1.0  # 0.0, not -0.0 (it is printed and compared as JSON)


def test_greedy_rollout_energy_excludes_the_goal_reward_whatever_its_size():
    env = HopperEnv(Terrain(LEVELS, (0, 0), (2, 1)), rewards=Rewards(goal=3.0), observation="index")
    table = QTable(6)
    with torch.no_grad():
        for s, a in ((0, RIGHT), (1, RIGHT), (2, DOWN)):
            table.q[s, a] = 1.0
    g = greedy_rollout(greedy_q_table(table, env), env, gamma=1.0)
    assert (g.energy, g.discounted_return) == (0.15, pytest.approx(3.0 - 0.15))



def test_greedy_rollout_energy_is_rounded_to_the_oracles_decimals():
    from hopper_rl.oracle import build_model, path_energy

    # walk, hop (0.1), roll (0.0123456789): 0.1123456789, rounded to 9 decimals as the oracle rounds
    terrain = Terrain(LEVELS, (0, 0), (2, 1))
    rewards = Rewards(roll=-0.0123456789)
    env = HopperEnv(terrain, rewards=rewards, observation="index")
    table = QTable(6)
    with torch.no_grad():
        for s, a in ((0, RIGHT), (1, RIGHT), (2, DOWN)):
            table.q[s, a] = 1.0
    g = greedy_rollout(greedy_q_table(table, env), env, gamma=1.0)
    assert g.path == [(0, 0), (1, 0), (2, 0), (2, 1)]
    assert g.energy == 0.112345679 == path_energy(build_model(terrain, rewards), g.path)

# ---------------------------------------------------------------------------------------------
# Replay memories: kinds, seeds
# ---------------------------------------------------------------------------------------------
def test_replay_kinds_and_refusals():
    uniform = make_replay(compose_cfg("replay=uniform").replay, batch_size=8)
    assert not is_prioritized(uniform)
    assert is_prioritized(make_replay(compose_cfg("replay=prioritized").replay, batch_size=8))
    seg = make_replay(compose_cfg("replay=prioritized", "replay.sampling=segments").replay, batch_size=8, seed=1)
    assert is_prioritized(seg)
    bad = compose_cfg("replay=uniform").replay
    bad.kind = "fifo"
    with pytest.raises(HopperError, match=r"^replay.kind must be 'uniform' or 'prioritized', got 'fifo'$"):
        make_replay(bad, batch_size=8)
    bad = compose_cfg("replay=prioritized").replay
    bad.sampling = "stratified"
    with pytest.raises(HopperError, match=r"^replay.sampling must be one of .*, got 'stratified'$"):
        make_replay(bad, batch_size=8)


@pytest.mark.parametrize("kind", ["uniform", "prioritized", "segments"])
def test_replay_seed_makes_sampling_reproducible(kind):
    overrides = ["replay=prioritized", "replay.sampling=segments"] if kind == "segments" else [f"replay={kind}"]

    def draws(seed: int) -> list[int]:
        rb = make_replay(compose_cfg(*overrides).replay, batch_size=16, seed=seed)
        rb.extend(TensorDict({"observation": torch.arange(50.0).unsqueeze(-1)}, batch_size=[50]))
        sample = rb.sample()  # the memory's own batch size
        assert sample.batch_size == (16,)
        return sample["observation"].squeeze(-1).long().tolist()

    assert draws(3) == draws(3)
    assert draws(3) != draws(4)
    rb = make_replay(compose_cfg(*overrides).replay, batch_size=16, seed=3)
    assert rb.storage.max_size == 20000  # replay.size (Table 2's memory)


# ---------------------------------------------------------------------------------------------
# Q networks: the exact layer structure each setting builds, and the refusals
# ---------------------------------------------------------------------------------------------
def _linears(net: torch.nn.Module) -> list[tuple[int, int, bool]]:
    return [(m.in_features, m.out_features, m.bias is not None) for m in net.modules()
            if isinstance(m, torch.nn.Linear)]


def test_network_structures():
    assert _linears(make_qnet(_agent("dqn"), 8)) == [(8, 15, True), (15, 15, True), (15, 4, True)]
    acts = [type(m).__name__ for m in make_qnet(_agent("dqn", activation="tanh"), 8).modules()
            if isinstance(m, (torch.nn.ReLU, torch.nn.Tanh, torch.nn.ELU))]
    assert acts == ["Tanh", "Tanh"]
    # dueling: features 8 -> 15 -> 15 (activated), value 15 -> 1, advantage 15 -> 4
    duel = make_qnet(_agent("dueling"), 8)
    assert _linears(duel.features) == [(8, 15, True), (15, 15, True)]
    assert _linears(duel.value) == [(15, 1, True)] and _linears(duel.advantage) == [(15, 4, True)]
    assert isinstance(list(duel.features.modules())[-1], torch.nn.ReLU)  # the last feature layer is activated
    # a one-hot input, no hidden layer, no bias: a Q table as a linear map
    assert _linears(make_qnet(_agent("dqn", hidden=[], bias=False), 36)) == [(36, 4, False)]
    table = make_qnet(_agent("tabular"), 1, num_states=6)
    assert isinstance(table, QTable) and table.q.shape == (6, 4) and (table.q == -1000.0).all()
    assert table(torch.tensor([[5.0], [0.0]])).shape == (2, 4)


def test_paper_dueling_form_is_v_plus_a():
    torch.manual_seed(0)
    paper = make_qnet(_agent("dueling", dueling_form="paper"), 8)
    mean = make_qnet(_agent("dueling"), 8)
    mean.load_state_dict(paper.state_dict())  # the same streams and parameters
    x = torch.randn(3, 8)
    v, a = paper.value(paper.features(x)), paper.advantage(paper.features(x))
    torch.testing.assert_close(paper(x), v + a)
    torch.testing.assert_close(mean(x), v + a - a.mean(-1, keepdim=True))


@pytest.mark.parametrize("levels,k,expected", [(1, 2, 1), (4, 2, 2), (5, 2, 3), (7, 7, 1), (8, 7, 2), (3, 1, 3)])
def test_layers_grow_with_height_levels(levels, k, expected):
    from hopper_rl.agents.networks import count_height_levels, hidden_sizes

    assert hidden_sizes(_agent("dqn", layers_per_levels=k), levels) == [15] * expected
    # the width is agent.hidden[0], whatever follows it (one entry, or a width of 1, is enough)
    assert hidden_sizes(_agent("dqn", layers_per_levels=k, hidden=[7]), levels) == [7] * expected
    assert hidden_sizes(_agent("dqn", layers_per_levels=k, hidden=[1, 9]), levels) == [1] * expected
    assert count_height_levels(np.array([[-2, 0], [1, 4]])) == 7
    assert hidden_sizes(_agent("dqn"), levels) == [15, 15]  # null: agent.hidden as given


@pytest.mark.parametrize("changes,obs_dim,message", [
    ({"activation": "gelu"}, 8, r"^agent.activation must be one of \['elu', 'relu', 'tanh'\], got 'gelu'$"),
    ({"hidden": [15, 0]}, 8, r"^agent.hidden must list positive layer sizes \(at least one for dueling\), "
                             r"got \[15, 0\]$"),
    ({"dueling": True, "hidden": []}, 8, r"^agent.hidden must list positive layer sizes"),
    ({"dueling_form": "max"}, 8, r"^agent.dueling_form must be one of \('mean', 'paper'\), got 'max'$"),
    ({"table": True}, 8, r"^agent.table needs env.observation=index$"),
    ({"layers_per_levels": 0}, 8, r"^agent.layers_per_levels must be a positive integer or null, got 0$"),
    ({"layers_per_levels": True}, 8, r"^agent.layers_per_levels must be a positive integer or null, got True$"),
    ({"layers_per_levels": 2}, 8, "^" + re.escape("agent.layers_per_levels needs the map's number of height levels "
                                                  "(make_qnet(..., height_levels=count_height_levels(terrain.levels)))")
     + "$"),
    ({"layers_per_levels": 2, "hidden": []}, 8, r"^agent.layers_per_levels needs agent.hidden\[0\] as the layer"),
])
def test_network_refusals(changes, obs_dim, message):
    with pytest.raises(HopperError, match=message):
        make_qnet(_agent("dqn", **changes), obs_dim)


def test_network_defaults_of_a_partial_agent_config():
    from omegaconf import OmegaConf
    from torchrl.modules.models import DuelingMlpDQNet

    from hopper_rl.agents.networks import PaperDuelingMlpDQNet

    # a caller's config with only the keys make_qnet cannot do without: bias on, no table,
    # a table starting at 0, the centred (TorchRL) dueling form
    base = {"dueling": False, "activation": "relu", "hidden": [5]}
    assert _linears(make_qnet(OmegaConf.create(base), 3)) == [(3, 5, True), (5, 4, True)]
    table = make_qnet(OmegaConf.create({**base, "table": True}), 1, num_states=6)
    assert isinstance(table, QTable) and table.q.shape == (6, 4) and (table.q == 0.0).all()
    duel = make_qnet(OmegaConf.create({**base, "dueling": True}), 3)
    assert type(duel) is DuelingMlpDQNet
    assert type(make_qnet(OmegaConf.create({**base, "dueling": True, "dueling_form": "paper"}), 3)) \
        is PaperDuelingMlpDQNet


@pytest.mark.parametrize("form", ["mean", "paper"])
def test_three_layer_dueling_network_structure(form):
    # features 3 -> 5 -> 6 -> 7 (all activated), value 7 -> 1, advantage 7 -> 4
    duel = make_qnet(_agent("dueling", hidden=[5, 6, 7], dueling_form=form), 3)
    assert _linears(duel.features) == [(3, 5, True), (5, 6, True), (6, 7, True)]
    assert _linears(duel.value) == [(7, 1, True)] and _linears(duel.advantage) == [(7, 4, True)]
    assert duel(torch.zeros(2, 3)).shape == (2, 4)


def test_network_activations_and_width_one_layers():
    for name, cls in (("relu", "ReLU"), ("elu", "ELU"), ("tanh", "Tanh")):
        acts = [type(m).__name__ for m in make_qnet(_agent("dqn", activation=name), 8).modules()
                if isinstance(m, (torch.nn.ReLU, torch.nn.Tanh, torch.nn.ELU))]
        assert acts == [cls, cls], name
    # a layer of one unit is a positive size
    assert _linears(make_qnet(_agent("dqn", hidden=[1]), 8)) == [(8, 1, True), (1, 4, True)]
    duel = make_qnet(_agent("dueling", hidden=[1]), 8)
    assert _linears(duel.features) == [(8, 1, True)] and _linears(duel.value) == [(1, 1, True)]


def test_network_layers_grow_with_the_maps_height_levels():
    # 5 levels, one layer per 2: ceil(5 / 2) = 3 hidden layers of agent.hidden[0] = 7 units
    net = make_qnet(_agent("dqn", hidden=[7], layers_per_levels=2), 8, height_levels=5)
    assert _linears(net) == [(8, 7, True), (7, 7, True), (7, 7, True), (7, 4, True)]


@pytest.mark.parametrize("obs_dim,num_states", [(8, 36), (1, None), (1, 0)])
def test_q_table_needs_the_index_observation_and_the_number_of_states(obs_dim, num_states):
    with pytest.raises(HopperError, match=r"^agent.table needs env.observation=index$"):
        make_qnet(_agent("tabular"), obs_dim, num_states=num_states)


@pytest.mark.parametrize("sampling", ["independent", "segments"])
def test_replay_reads_priorities_from_the_td_error_key(sampling):
    # what the loop does after a step: update_tensordict_priority reads "td_error" at "index";
    # weights (p_i / p_min)^-β with p = (priority + eps)^alpha, β = 0.4 at the start
    cfg = compose_cfg("replay=prioritized", f"replay.sampling={sampling}").replay
    rb = make_replay(cfg, batch_size=8, seed=0)
    rb.extend(TensorDict({"observation": torch.zeros(4, 1)}, batch_size=[4]))
    rb.update_tensordict_priority(TensorDict({"index": torch.arange(4), "td_error": torch.tensor([1.0, 2.0, 4.0, 8.0])},
                                             batch_size=[4]))
    alpha, eps, beta = float(cfg.alpha), float(cfg.eps), float(cfg.beta)
    p = [(v + eps) ** alpha for v in (1.0, 2.0, 4.0, 8.0)]
    weights = _weights_by_index(rb)
    assert sorted(weights) == [0, 1, 2, 3]
    for i, w in weights.items():
        assert w == pytest.approx((p[i] / min(p)) ** -beta, rel=1e-5), i


def test_target_nets_are_frozen_and_get_no_gradient():
    agent = _agent("double_dueling")
    qnet = StackedQNet([make_qnet(agent, 3)], "relu")
    loss, _ = make_loss(agent, make_actor(qnet, SPEC), qnet)
    target = loss.target
    assert target is not qnet and not any(p.requires_grad for p in target.parameters())
    batch = TensorDict({"observation": torch.randn(1, 4, 3), "action": torch.tensor([[0, 1, 2, 3]]),
                        "next": {"observation": torch.randn(1, 4, 3), "reward": torch.ones(1, 4, 1),
                                 "terminated": torch.zeros(1, 4, 1, dtype=torch.bool),
                                 "done": torch.zeros(1, 4, 1, dtype=torch.bool)}}, batch_size=[1, 4])
    loss(batch)["loss"].backward()
    assert all(p.grad is None for p in target.parameters())
    assert all(p.grad is not None for p in qnet.parameters())


def test_a_replay_config_without_its_torchrl_nodes_is_refused():
    from omegaconf import OmegaConf

    # a caller's replay config from before the parts were built from TorchRL's nodes: no quiet
    # hand-built memory, a one-line refusal naming the node
    cfg = OmegaConf.create({"kind": "prioritized", "size": 100, "alpha": 0.6, "beta": 0.4, "eps": 1e-6})
    with pytest.raises(HopperError, match=r"^replay.torchrl.storage is missing: the config names no TorchRL"):
        make_replay(cfg, batch_size=8)
    # without replay.sampling: TorchRL's independent draws, as before
    cfg = OmegaConf.to_container(compose_cfg("replay=prioritized").replay, resolve=True)
    del cfg["sampling"]
    rb = make_replay(OmegaConf.create(cfg), batch_size=8)
    assert type(rb.sampler) is PrioritizedSampler and rb.storage.max_size == 20000


@pytest.mark.parametrize("reduction", [None, "mean", "sum"])
def test_loss_reduction_defaults_to_the_mean(reduction):
    from omegaconf import OmegaConf

    # an agent config without loss_reduction (None): the mean over the minibatch, TorchRL's default
    agent = OmegaConf.to_container(_agent("dqn"))
    agent.pop("loss_reduction", None)
    if reduction is not None:
        agent["loss_reduction"] = reduction
    agent = OmegaConf.create(agent)
    torch.manual_seed(0)
    qnet = StackedQNet([make_qnet(agent, 3)], "relu")
    loss, _ = make_loss(agent, make_actor(qnet, SPEC), qnet)
    assert loss.reduction == (reduction or "mean")
    batch = TensorDict({"observation": torch.randn(1, 4, 3), "action": torch.tensor([[0, 1, 2, 3]]),
                        "next": {"observation": torch.randn(1, 4, 3), "reward": torch.ones(1, 4, 1),
                                 "terminated": torch.ones(1, 4, 1, dtype=torch.bool),
                                 "done": torch.ones(1, 4, 1, dtype=torch.bool)}}, batch_size=[1, 4])
    with torch.no_grad():  # every row terminal: y = r = 1, so the loss is mean((Q(s, a) - 1)^2) (l2)
        q = qnet(batch["observation"]).gather(-1, batch["action"].unsqueeze(-1)).squeeze(-1)
    assert str(agent.loss) == "l2"
    want = ((q - 1.0) ** 2).sum() if reduction == "sum" else ((q - 1.0) ** 2).mean()
    torch.testing.assert_close(loss(batch)["loss"], want)
