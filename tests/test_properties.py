"""Property-based tests (Hypothesis): rules that must hold for every input, not only for the
examples written down elsewhere.

- §2.1 conversion: levels are monotone in altitude, ``(k l, (k+1) l]`` is level ``k`` and a
  boundary takes the lower level;
- the batched environment's transitions (table and TorchRL ``step``) equal ``rules.move`` on
  random small maps, truncation included;
- §4.2.2 perturbation: the count, ±1 changes exactly on the listed cells, never the start or goal;
- the min-energy path (Dijkstra) is feasible, scores what it claims, and no random feasible walk
  from the start to the goal beats it in (energy, steps).

Hypothesis runs derandomized (the same examples on every run, so a failure reproduces) and with
no deadline or "too slow" health check: a test must never pass or fail by timing.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.env.rules import NUM_ACTIONS, MoveKind, Rewards, move
from hopper_rl.errors import HopperError
from hopper_rl.oracle import build_model, min_energy_path, path_energy, reachable_states
from hopper_rl.oracle.graph import feasible
from hopper_rl.terrain import Terrain, altitude_to_levels, perturb

PROPS = settings(derandomize=True, deadline=None, database=None, max_examples=150,
                 suppress_health_check=[HealthCheck.too_slow])
FEW = settings(PROPS, max_examples=40)  # examples that build a TorchRL env


# -- strategies ---------------------------------------------------------------------------------
@st.composite
def terrains(draw, max_side: int = 5, spread: int = 3) -> Terrain:
    """A random level map of 2..max_side^2 cells with distinct start and goal."""
    h = draw(st.integers(1, max_side))
    w = draw(st.integers(2 if h == 1 else 1, max_side))
    levels = np.array(draw(st.lists(st.integers(-spread, spread), min_size=h * w, max_size=h * w))).reshape(h, w)
    start = draw(st.integers(0, h * w - 1))
    goal = draw(st.integers(0, h * w - 2))
    goal += goal >= start  # any cell but the start
    return Terrain(levels, (start % w, start // w), (goal % w, goal // w))


bouncing_heights = st.floats(0.01, 10.0, allow_nan=False)


# -- §2.1 conversion ------------------------------------------------------------------------------
@PROPS
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=2, max_size=50), bouncing_heights)
def test_levels_are_monotone_in_altitude(altitudes, l):  # noqa: E741
    levels = altitude_to_levels(np.sort(np.array(altitudes)), l)
    assert (np.diff(levels) >= 0).all()


@PROPS
@given(st.integers(-1000, 1000), st.floats(1e-6, 1.0), bouncing_heights)
def test_interval_k_l_to_k_plus_one_l_is_level_k(k, frac, l):  # noqa: E741
    # altitude in (k l, (k+1) l]; frac = 1 is the upper boundary, which still belongs to level k
    assert altitude_to_levels(np.array([(k + frac) * l]), l).tolist() == [k]


@PROPS
@given(st.integers(-1000, 1000), bouncing_heights)
def test_a_boundary_takes_the_lower_level(k, l):  # noqa: E741
    # exactly on k l (as floating point computes it): the lower interval's level, k - 1
    assert altitude_to_levels(np.array([k * l]), l).tolist() == [k - 1]


# -- the environment is the rules ---------------------------------------------------------------
@FEW
@given(terrains(), st.sampled_from(["blocked", "hazard"]))
def test_env_transition_table_is_rules_move(t, off_map):
    env = HopperEnv(t, off_map=off_map)
    states = torch.arange(t.levels.size).repeat_interleave(NUM_ACTIONS)
    actions = torch.arange(NUM_ACTIONS).repeat(t.levels.size)
    nxt, reward, terminated = env.transition(states, actions)
    goal_hit = env.reached_goal(states, actions)
    for s, a, n, r, term, hit in zip(states.tolist(), actions.tolist(), nxt.tolist(), reward.tolist(),
                                     terminated.tolist(), goal_hit.tolist(), strict=True):
        step = move(t.levels, t.cell(s), a, t.goal, Rewards(), off_map)
        assert (t.cell(n), term, hit) == (step.cell, step.terminal, step.reached_goal), (s, a)
        assert r == pytest.approx(step.reward, abs=1e-6), (s, a)


@FEW
@given(terrains(max_side=4), st.sampled_from(["blocked", "hazard"]), st.integers(1, 6),
       st.lists(st.integers(0, NUM_ACTIONS - 1), min_size=1, max_size=25))
def test_env_step_follows_rules_move(t, off_map, max_steps, actions):
    """One rover stepped through TorchRL (step, then a reset when done) against ``move``."""
    env = HopperEnv(t, off_map=off_map, max_steps=max_steps)
    td = env.reset()
    cell, steps = t.start, 0
    for a in actions:
        td.set("action", torch.tensor([a]))
        out, td = env.step_and_maybe_reset(td)  # as the collector steps it
        step = move(t.levels, cell, a, t.goal, Rewards(), off_map)
        steps += 1
        truncated = steps >= max_steps and not step.terminal
        nxt = out["next"]
        assert tuple(nxt["cell"][0].tolist()) == step.cell
        assert float(nxt["reward"]) == pytest.approx(step.reward, abs=1e-6)
        assert (bool(nxt["terminated"]), bool(nxt["truncated"]), bool(nxt["done"])) == (
            step.terminal, truncated, step.terminal or truncated)
        cell = step.cell
        if step.terminal or truncated:  # the rover starts again from the start cell
            cell, steps = t.start, 0
        assert tuple(td["cell"][0].tolist()) == cell


# -- §4.2.2 perturbation --------------------------------------------------------------------------
@PROPS
@given(terrains(max_side=6), st.floats(0, 100), st.integers(0, 2**32 - 1))
def test_perturbation_count_signs_and_exclusions(t, percent, seed):
    n = t.levels.size
    count = int(round(percent / 100.0 * n))
    if count > n - 2:  # more cells than there are besides the start and goal
        with pytest.raises(HopperError, match="cannot perturb"):
            perturb(t, percent, seed)
        return
    p = perturb(t, percent, seed)
    assert len(p.perturbed) == count == len(set(p.perturbed))
    diff = p.levels - t.levels
    changed = {(int(x), int(y)) for y, x in zip(*np.nonzero(diff), strict=True)}
    assert changed == set(p.perturbed)
    assert set(np.abs(diff[diff != 0]).tolist()) <= {1}
    assert t.start not in changed and t.goal not in changed
    assert p.perturbed == tuple(sorted(p.perturbed, key=t.index))  # sorted by flat index
    assert (p.start, p.goal) == (t.start, t.goal)
    q = perturb(t, percent, seed)  # reproducible
    assert q.perturbed == p.perturbed and np.array_equal(q.levels, p.levels)


@PROPS
@given(terrains(max_side=4), st.integers(0, 2**32 - 1))
def test_perturbing_all_free_cells_changes_every_cell_but_start_and_goal(t, seed):
    # percent chosen so that count == cells - 2: without the exclusion the start or the goal
    # would be drawn for almost every seed
    n = t.levels.size
    assume(n >= 3)
    percent = 100.0 * (n - 2) / n
    p = perturb(t, percent, seed)
    assert set(p.perturbed) == {t.cell(i) for i in range(n)} - {t.start, t.goal}


# -- Dijkstra against random feasible walks ---------------------------------------------------------
def _random_feasible_walk(model, rng: np.random.Generator, max_steps: int = 200) -> list[tuple[int, int]] | None:
    """Cells of a random walk by feasible moves from the start, up to the goal (None if not reached)."""
    t = model.terrain
    s, goal = t.index(t.start), t.index(t.goal)
    path = [t.start]
    for _ in range(max_steps):
        options = [a for a in range(NUM_ACTIONS) if feasible(model, s, a)]
        if not options:
            return None
        s = int(model.next_state[s, rng.choice(options)])
        path.append(t.cell(s))
        if s == goal:
            return path
    return None


@settings(PROPS, max_examples=60)
@given(terrains(max_side=4, spread=2), st.sampled_from(["blocked", "hazard"]), st.integers(0, 2**32 - 1))
def test_min_energy_path_is_never_beaten_by_a_random_feasible_walk(t, off_map, seed):
    model = build_model(t, Rewards(), off_map)
    best = min_energy_path(model)
    reachable = t.index(t.goal) in reachable_states(model)
    assert (best is not None) == reachable
    rng = np.random.default_rng(seed)
    # on these maps (<= 16 cells) 200 random feasible steps reach a reachable goal nearly always
    walks = [w for w in (_random_feasible_walk(model, rng) for _ in range(5)) if w is not None]
    if best is None:
        assert walks == []  # no walk reaches a goal the planner calls unreachable
        return
    assert best.path[0] == t.start and best.path[-1] == t.goal and best.steps == len(best.path) - 1
    assert path_energy(model, best.path) == best.energy  # feasible, and its energy is what it claims
    assert sum(best.moves.values()) == best.steps
    assert best.energy == pytest.approx(0.05 * best.moves["roll"] + 0.1 * best.moves["hop"])
    for walk in walks:
        energy = path_energy(model, walk)
        assert energy is not None
        assert (best.energy, best.steps) <= (energy, len(walk) - 1), walk


@PROPS
@given(terrains(max_side=4, spread=2))
def test_min_energy_moves_are_never_hazards(t):
    model = build_model(t, Rewards(), "blocked")
    best = min_energy_path(model)
    assume(best is not None)
    for a_cell, b_cell in zip(best.path, best.path[1:], strict=False):
        s = t.index(a_cell)
        kinds = {MoveKind(model.kind[s, a]) for a in range(NUM_ACTIONS) if model.next_state[s, a] == t.index(b_cell)}
        assert kinds and kinds <= {MoveKind.WALK, MoveKind.ROLL, MoveKind.HOP}


@FEW
@given(terrains(max_side=4), st.sampled_from(["blocked", "hazard"]), st.data())
def test_transition_table_with_cost_scale_is_rules_move(t, off_map, data):
    """The vectorised table against ``move`` cell by cell, with a per-cell cost factor (gravity)."""
    from hopper_rl.env.rules import move_cost_scale, transition_table

    factors = data.draw(st.lists(st.floats(0.25, 4.0), min_size=t.levels.size, max_size=t.levels.size))
    scale = np.array(factors).reshape(t.levels.shape)
    rewards = Rewards(walk=-0.01, roll=-0.05, hop=-0.1, goal=10.0, hazard=-5.0)
    table = transition_table(t.levels, t.goal, rewards, off_map, scale)
    for s in range(t.levels.size):
        for a in range(NUM_ACTIONS):
            step = move(t.levels, t.cell(s), a, t.goal, rewards, off_map, scale)
            assert t.cell(int(table.next_state[s, a])) == step.cell
            assert (bool(table.terminal[s, a]), bool(table.reached_goal[s, a])) == (step.terminal, step.reached_goal)
            assert int(table.kind[s, a]) == int(step.kind)
            assert table.reward[s, a] == pytest.approx(step.reward, abs=1e-12)
            if step.kind in (MoveKind.WALK, MoveKind.ROLL, MoveKind.HOP, MoveKind.BLOCKED):
                own = rewards.of(step.kind) * move_cost_scale(scale, t.cell(s), step.cell)
                assert step.reward == pytest.approx(own + (rewards.goal if step.reached_goal else 0.0))
