"""experiments/mechanism/representability.py: the Q* it regresses on is the discounted MDP's exact
optimum (against a value iteration written here from the rules as documented), and on a map small
enough for the paper's 2 x 15 network its supervised fit gives Q*'s greedy policy on every cell."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import torch
from helpers import compose_cfg

from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.env.rules import Rewards
from hopper_rl.terrain import Terrain

SCRIPT = Path(__file__).resolve().parent.parent / "experiments" / "mechanism" / "representability.py"

# 5 x 5 levels (row y, column x): walls of 3s and 2s (hazards), a pit of -1; the optimal route from
# the bottom-left to the top-right walks, rolls and hops, and every decision gap of Q* is >= 0.14
LEVELS = np.array([
    [0, 2, 0, 1, 1],
    [3, 1, 3, 3, 1],
    [1, 2, 3, 0, 1],
    [0, -1, 1, -1, 1],
    [0, 0, 1, 0, 3],
])
START, GOAL = (0, 4), (4, 0)
GAMMA = 0.9


def _module():
    spec = importlib.util.spec_from_file_location("representability", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["representability"] = mod  # dataclasses resolve their module by name
    spec.loader.exec_module(mod)
    return mod


def _value_iteration(levels: np.ndarray, goal: tuple[int, int], gamma: float, walk: float = 0.0,
                     roll: float = -0.05, hop: float = -0.1, goal_reward: float = 10.0,
                     hazard: float = -5.0) -> np.ndarray:
    """Q* of the rules as the paper and hopper_rl/env/rules.py state them, written from scratch:
    actions up (y - 1), down (y + 1), left (x - 1), right (x + 1); a move off the map stays and costs
    a walk (0); a level change of 0 / -1 / +1 is a walk (0) / roll (-0.05) / hop (-0.1); more than
    one level is a hazard (-5, terminal); entering the goal adds +10 and ends the episode. (The
    rewards are arguments for a learning reward's Q*, e.g. walk = -step cost.)"""
    h, w = levels.shape
    deltas = [(0, -1), (0, 1), (-1, 0), (1, 0)]
    cost = {0: walk, -1: roll, 1: hop}
    nxt = np.zeros((h * w, 4), int)
    rew = np.zeros((h * w, 4))
    end = np.zeros((h * w, 4), bool)
    for y in range(h):
        for x in range(w):
            s = y * w + x
            for a, (dx, dy) in enumerate(deltas):
                nx, ny = x + dx, y + dy
                if not (0 <= nx < w and 0 <= ny < h):
                    nxt[s, a], rew[s, a] = s, walk
                    continue
                d = int(levels[ny, nx] - levels[y, x])
                nxt[s, a] = ny * w + nx
                if abs(d) > 1:
                    rew[s, a], end[s, a] = hazard, True
                else:
                    rew[s, a] = cost[d] + (goal_reward if (nx, ny) == goal else 0.0)
                    end[s, a] = (nx, ny) == goal
    v = np.zeros(h * w)
    g = goal[1] * w + goal[0]
    for _ in range(100_000):  # γ = 1: wandering values sink by the step cost per sweep
        q = rew + np.where(end, 0.0, gamma) * v[nxt]
        new = q.max(axis=1)
        new[g] = 0.0
        if np.abs(new - v).max() < 1e-14:
            break
        v = new
    q = rew + np.where(end, 0.0, gamma) * v[nxt]
    q[g] = 0.0
    return q


def _problem(mod):
    terrain = Terrain(LEVELS, START, GOAL, name="tiny")
    env = HopperEnv(terrain, observation="vertices")  # the paper's observation, as +exp=... uses it
    agent = compose_cfg().agent  # the config's agent: 2 x 15 ReLU, dueling head
    return mod.make_problem("tiny", terrain, Rewards(), GAMMA, "blocked", env, agent)


def test_q_star_is_the_exact_optimum_and_the_paper_net_fits_it_on_a_tiny_map():
    torch.set_num_threads(1)
    mod = _module()
    p = _problem(mod)
    assert (list(p.agent.hidden), bool(p.agent.dueling)) == ([15, 15], True)
    np.testing.assert_allclose(p.q_star, _value_iteration(LEVELS, GOAL, GAMMA), rtol=0, atol=1e-9)
    # the map's decisions are clear enough for an exact greedy policy to be a fair demand
    gaps = [mod.decision_gap(p.q_star[s], p.optimal[s]) for s in p.rows]
    assert min(g for g in gaps if g is not None) > 0.1
    f = mod.fit(p, mod.agent_variant(p.agent, "2x15"), mod.grid([0, 1], [1e-2]), max_steps=3000, patience=500)
    best = int(np.argmin(f.mse))
    sc = mod.score(p, f.q[best])
    assert sc["agree_all"] == 1.0, sc
    assert sc["reaches_goal"] and sc["routes"]["discounted"]["agree"] == 1.0
    assert f.mse[best] < 5e-3
    # the fitted network is make_qnet's own module: its forward gives the Q table scored
    with torch.no_grad():
        q_mod = f.nets[best](p.env.observations).double().numpy()
    np.testing.assert_allclose(q_mod, f.q[best], atol=1e-6)


def test_per_network_adam_is_torch_adam():
    """The script's Adam, one lr per network, is torch.optim.Adam run on each network alone."""
    mod = _module()
    torch.manual_seed(0)
    stacked = [torch.randn(2, 3, 4, requires_grad=True), torch.randn(2, 4, 1, requires_grad=True)]
    lrs = (1e-2, 3e-3)
    alone = [[t[k].detach().clone().requires_grad_(True) for t in stacked] for k in range(2)]
    mine = mod.Adam(stacked, torch.tensor(lrs))
    ref = [torch.optim.Adam(alone[k], lr=lrs[k]) for k in range(2)]
    for step in range(5):
        for ps in (stacked, *alone):
            for t in ps:
                t.grad = None
            sum(((t - step) ** 3).sum() for t in ps).backward()  # elementwise: slice k's gradient is network k's
        mine.step()
        for opt in ref:
            opt.step()
    for k in range(2):
        for t, r in zip(stacked, alone[k], strict=True):
            torch.testing.assert_close(t[k].detach(), r.detach(), rtol=0, atol=1e-6)


def test_a_learning_objective_fits_its_own_q_star_and_is_scored_on_the_env_energy():
    """The §4 options: Q* of what the agent learns (γ = 1, a learning reward: minus the energy, a step
    cost, its own goal and hazard) against the test's value iteration, scored on env.reward's energy;
    ``smallest`` stops at the first arch whose best fit is min-energy optimal; the report's table."""
    torch.set_num_threads(1)
    mod = _module()
    terrain = Terrain(LEVELS, START, GOAL, name="tiny")
    env = HopperEnv(terrain, observation="vertices")
    agent = compose_cfg().agent
    # a step cost of 0.02 (g1's is 0.001): walking decisions clear enough for a small net on this map
    learning = Rewards(walk=-0.02, roll=-0.07, hop=-0.12, goal=10.0, hazard=-5.0)
    p = mod.make_problem("tiny", terrain, Rewards(), 1.0, "blocked", env, agent, learning)
    want = _value_iteration(LEVELS, GOAL, 1.0, walk=-0.02, roll=-0.07, hop=-0.12)
    np.testing.assert_allclose(p.q_star, want, rtol=0, atol=1e-9)
    assert p.model.rewards == Rewards()  # energies stay the environment's
    exact = mod.score(p, p.q_star)
    assert exact["reaches_goal"] and exact["min_energy_optimal"] and exact["discounted_gap"] is None
    assert exact["energy"] == p.min_energy.energy
    # 2 x 15 does not get it (its best fit's greedy path misses), 2 x 30 does; 3 x 30 is then not fitted
    r = mod.run_map(p, ["2x15", "2x30", "3x30"], [0, 1], [1e-2], 3000, 500, smallest=True)
    assert list(r["archs"]) == ["2x15", "2x30"]
    assert not mod.solved(r["archs"]["2x15"]) and mod.solved(r["archs"]["2x30"])
    assert r["archs"]["2x30"]["any_min_energy_optimal"] == 2
    r["observation"], r["objective"] = "vertices", "g1"
    meta = {"command": "c", "wall_s": 1.0, "cpu_s": 1.0, "restarts": 2, "lrs": [1e-2], "steps": 3000,
            "archs": ["2x15", "2x30", "3x30"], "smallest": True, "long_steps": 0}
    for a in r["archs"].values():
        a.pop("_q_best")
    md = mod.markdown([r], meta)
    assert "| tiny | `g1` | yes | **2x30** (MSE" in md and "2x30 on `vertices`" in md, md


def test_load_problem_sets_the_observation_and_the_objective():
    """``load_problem`` composes the objective's overrides and env.observation: a relative (2-number)
    input, γ = 1 on the learning reward, whose exact Q* flies the min-energy route of the discrete map."""
    mod = _module()
    p = mod.load_problem("discrete", "relative", "g1")
    assert p.env.observations.shape[1] == 2 and p.gamma == 1.0 and p.observation == "relative"
    assert p.learning is not None and p.learning.goal == 10.0 and abs(p.learning.hop + 0.101) < 1e-12
    assert p.model.rewards.hop == -0.1 and p.name == "discrete · relative · g1"
    assert mod.score(p, p.q_star)["min_energy_optimal"]
    assert mod.load_problem("discrete").name == "discrete"  # the committed run's names are unchanged


def test_a_fourier_arch_fits_through_make_qnets_encoded_network():
    # "2x15-f3": agent.fourier_octaves=3 in front of 2 x 15; the stacked fit is the encoded module's
    # own forward (fit() asserts it), and the encoding lowers the error on the same steps
    torch.set_num_threads(1)
    mod = _module()
    p = _problem(mod)
    agent = mod.agent_variant(p.agent, "2x15-f3")
    assert agent.fourier_octaves == 3 and list(agent.hidden) == [15, 15]
    assert mod.agent_variant(p.agent, "2x15").fourier_octaves == 0
    encoded = mod.fit(p, agent, mod.grid([0], [1e-2]), max_steps=400, patience=400)
    plain = mod.fit(p, mod.agent_variant(p.agent, "2x15"), mod.grid([0], [1e-2]), max_steps=400, patience=400)
    from hopper_rl.agents.networks import EncodedQNet
    assert isinstance(encoded.nets[0], EncodedQNet)
    with torch.no_grad():
        q_mod = encoded.nets[0](p.env.observations).double().numpy()
    np.testing.assert_allclose(q_mod, encoded.q[0], atol=1e-6)
    assert encoded.mse[0] < plain.mse[0]
