"""Stress: random maps (2-40 cells a side, random levels, start, goal, rewards, off-map rule, γ)
through the oracle and the batched environment.

Per map: the oracle solves it without crashing; the environment, stepping one rover per
(cell, action), gives the oracle model's next cell, reward and termination for every pair; its
feasible moves are the oracle's; reachability, the min-energy (energy, steps) optimum and the
discounted optimum recomputed from the environment's own transitions equal the oracle's; and the
oracle's min-energy path, replayed through the environment, ends in the goal at the oracle's energy.

Maps 0-99 run in the default suite (two chunks of 50); all 1000 with ``-m slow``.
"""

from __future__ import annotations

import heapq
from collections import deque

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from hopper_rl.env import HopperEnv, Rewards
from hopper_rl.oracle import build_model, solve
from hopper_rl.oracle.graph import feasible
from hopper_rl.terrain import Terrain

CHUNK = 50
MAPS = 1000
FAST_CHUNKS = 2  # 100 maps in the default suite


def random_terrain(rng: np.random.Generator) -> Terrain:
    h, w = (int(v) for v in rng.integers(2, 41, size=2))
    ys, xs = np.mgrid[0:h, 0:w]
    kind = int(rng.integers(4))
    if kind == 0:  # independent levels: mostly cliffs, often unreachable
        spread = int(rng.choice([0, 1, 2, 3, 6]))
        levels = rng.integers(-spread, spread + 1, size=(h, w))
    elif kind == 1:  # smooth hills: long routes of rolls and hops
        a, b = rng.uniform(0, 4, size=2)
        fx, fy = rng.uniform(1.5, 8, size=2)
        px, py = rng.uniform(0, 2 * np.pi, size=2)
        levels = np.floor(a * np.sin(xs / fx + px) + b * np.cos(ys / fy + py))
    elif kind == 2:  # flat ground with walls and gaps: detours
        levels = np.zeros((h, w))
        for _ in range(int(rng.integers(0, 6))):
            if rng.random() < 0.5:
                levels[int(rng.integers(h)), :] = 3
            else:
                levels[:, int(rng.integers(w))] = 3
        holes = rng.random((h, w)) < 0.15
        levels[holes] = 0
    else:  # terraces: steps of one level along x, random offsets per row
        steps = rng.random((h, w)) < 0.3
        levels = np.cumsum(steps, axis=1) + rng.integers(0, 2, size=(h, 1))
    levels = levels.astype(np.int64) + int(rng.integers(-10**9, 10**9))  # absolute levels do not matter
    cells = h * w
    s, g = rng.choice(cells, size=2, replace=False)
    return Terrain(levels, (int(s % w), int(s // w)), (int(g % w), int(g // w)), name=f"random{kind}")


def random_setting(rng: np.random.Generator) -> tuple[Rewards, float, str]:
    gamma = float(rng.choice([0.5, 0.9, 0.99, 1.0]))
    # Costs in thousandths, so the test's integer Dijkstra has no rounding ties to break.
    walk = 0.0 if gamma == 1.0 else -float(rng.choice([0, 1, 10])) / 1000
    roll, hop = -float(rng.choice([0, 20, 50])) / 1000, -float(rng.choice([50, 100, 200])) / 1000
    rewards = Rewards(walk=walk, roll=roll, hop=hop, goal=float(rng.choice([1.0, 10.0])),
                      hazard=float(rng.choice([-1.0, -5.0])))
    return rewards, gamma, str(rng.choice(["blocked", "hazard"]))


def _min_energy(nxt: np.ndarray, cost: np.ndarray, ok: np.ndarray, start: int, goal: int) -> tuple[int, int] | None:
    """Lexicographic (energy in thousandths, steps) by Dijkstra over the environment's feasible moves."""
    best = {start: (0, 0)}
    heap = [(0, 0, start)]
    done: set[int] = set()
    while heap:
        e, k, s = heapq.heappop(heap)
        if s in done:
            continue
        done.add(s)
        if s == goal:
            return e, k
        for a in np.flatnonzero(ok[s]):
            n, key = int(nxt[s, a]), (e + int(cost[s, a]), k + 1)
            if n not in best or key < best[n]:
                best[n] = key
                heapq.heappush(heap, (*key, n))
    return None


def _discounted_value(nxt: np.ndarray, reward: np.ndarray, terminal: np.ndarray, goal: int, gamma: float,
                      start: int) -> float:
    v = np.zeros(nxt.shape[0])
    cont = np.where(terminal, 0.0, gamma)
    for _ in range(200_000):
        new = (reward + cont * v[nxt]).max(axis=1)
        new[goal] = 0.0
        if np.max(np.abs(new - v)) <= 1e-12:
            break
        v = new
    return float((reward[start] + cont[start] * new[nxt[start]]).max())


def check_map(seed: int) -> bool:
    """Run every check on map ``seed``; returns whether its goal was reachable."""
    rng = np.random.default_rng(seed)
    t = random_terrain(rng)
    rewards, gamma, off_map = random_setting(rng)
    plan = solve(t, rewards, gamma, off_map)
    model = build_model(t, rewards, off_map)
    n_states = t.levels.size
    start, goal = t.index(t.start), t.index(t.goal)

    # every (cell, action) at once: rover i sits on cell i // 4 and takes action i % 4
    env = HopperEnv(t, num_envs=n_states * 4, rewards=rewards, off_map=off_map, max_steps=10_000)
    env.reset()
    states = torch.arange(n_states).repeat_interleave(4)
    actions = torch.arange(4).repeat(n_states)
    env.state = states.clone()
    out = env.step(TensorDict({"action": actions}, batch_size=[n_states * 4]))["next"]
    cell = out["cell"].numpy()
    nxt = (cell[:, 1] * t.width + cell[:, 0]).reshape(n_states, 4)
    reward = out["reward"].squeeze(-1).double().numpy().reshape(n_states, 4)
    terminal = out["terminated"].squeeze(-1).numpy().reshape(n_states, 4)
    goal_hit = env.reached_goal(states, actions).numpy().reshape(n_states, 4)
    assert np.array_equal(nxt, model.next_state), f"map {seed}: next cells differ"
    assert np.allclose(reward, model.reward, atol=1e-6), f"map {seed}: rewards differ"
    assert np.array_equal(terminal, model.terminal), f"map {seed}: termination differs"
    assert np.array_equal(goal_hit, model.reached_goal), f"map {seed}: goal arrivals differ"
    assert not out["truncated"].any()
    t_next, t_reward, t_term = env.transition(states, actions)  # the raw table the loop uses
    assert np.array_equal(t_next.numpy().reshape(n_states, 4), nxt)
    assert np.array_equal(t_term.numpy().reshape(n_states, 4), terminal)

    # feasible: the rover moves and survives (or arrives); the oracle's rule, from the env's output
    ok = (nxt != np.arange(n_states)[:, None]) & (~terminal | goal_hit)
    oracle_ok = np.array([[feasible(model, s, a) for a in range(4)] for s in range(n_states)])
    assert np.array_equal(ok, oracle_ok), f"map {seed}: feasible moves differ"

    seen, queue = {start}, deque([start])
    while queue:
        s = queue.popleft()
        if s == goal:
            continue
        for a in np.flatnonzero(ok[s]):
            if int(nxt[s, a]) not in seen:
                seen.add(int(nxt[s, a]))
                queue.append(int(nxt[s, a]))
    assert plan.reachable == (goal in seen), f"map {seed}: reachability differs"

    cost = np.rint(-(reward - np.where(goal_hit, rewards.goal, 0.0)) * 1000).astype(np.int64)
    me = _min_energy(nxt, cost, ok, start, goal)
    value = _discounted_value(nxt, reward, terminal, goal, gamma, start)
    assert plan.discounted.value == pytest.approx(value, abs=1e-6), f"map {seed}: discounted optimum differs"
    if not plan.reachable:
        assert me is None and plan.min_energy is None
        return False
    assert me is not None and (round(plan.min_energy.energy * 1000), plan.min_energy.steps) == me, f"map {seed}"

    # the oracle's path, one rover, through env.step
    rover = HopperEnv(t, num_envs=1, rewards=rewards, off_map=off_map, max_steps=10_000)
    td = rover.reset()
    total = 0.0
    path = plan.min_energy.path
    for i, (a_cell, b_cell) in enumerate(zip(path, path[1:], strict=False)):
        s, b = t.index(a_cell), t.index(b_cell)
        action = next(a for a in range(4) if ok[s, a] and nxt[s, a] == b)
        td["action"] = torch.tensor([action])
        td = rover.step(td)["next"]
        total += float(td["reward"])
        assert bool(td["terminated"]) == (i == len(path) - 2), f"map {seed}: path ends early or late"
    assert tuple(td["cell"][0].tolist()) == t.goal
    assert -(total - rewards.goal) == pytest.approx(plan.min_energy.energy, abs=1e-5)
    return True


def _chunk(chunk: int) -> None:
    reachable = [check_map(seed) for seed in range(chunk * CHUNK, (chunk + 1) * CHUNK)]
    # both outcomes occur in every chunk, so neither branch of the checks is left untried
    assert 0 < sum(reachable) < CHUNK


@pytest.mark.parametrize("chunk", range(FAST_CHUNKS))
def test_random_maps(chunk):
    _chunk(chunk)


@pytest.mark.slow
@pytest.mark.parametrize("chunk", range(FAST_CHUNKS, MAPS // CHUNK))
def test_random_maps_all(chunk):
    _chunk(chunk)


def test_map_sizes_span_the_range():
    sizes = [random_terrain(np.random.default_rng(seed)).levels.shape for seed in range(MAPS)]
    assert min(min(s) for s in sizes) == 2 and max(max(s) for s in sizes) == 40
