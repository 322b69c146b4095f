"""Stochastic transitions (Eq. 3, ``env.slip``): the environment's slip model, the exact stochastic
oracle, and Monte-Carlo rollouts (numpy and the TorchRL environment) held against each other.

Statistical checks use 5 standard errors of the Monte-Carlo mean (a false alarm about once in
3.5 million per comparison), never the expected value itself."""

import numpy as np
import pytest
import torch
from conftest import random_levels
from helpers import compose_cfg
from tensordict import TensorDict

from hopper_rl.env import HopperEnv, Rewards
from hopper_rl.errors import HopperError
from hopper_rl.oracle import build_model, solve, value_iteration
from hopper_rl.oracle import stochastic as st
from hopper_rl.terrain import Terrain, discrete
from hopper_rl.train.inputs import validate

# A 5 x 4 map with walks, rolls, hops and hazards (3-level cliffs) beside the route.
LEVELS = np.array([
    [0, 0, 1, 1, 2],
    [0, 3, 1, 2, 2],
    [0, 0, 0, 3, 1],
    [1, 0, 0, 0, 0],
])
SMALL = Terrain(LEVELS, (0, 3), (4, 0))
Z = 5.0  # standard errors


def _close(exact: float, mc: float, se: float, floor: float = 1e-3) -> bool:
    # floor: a mean of all-equal samples has se 0; allow one sample's worth of discreteness
    return abs(exact - mc) <= Z * max(se, floor)


def test_kernel_rows_are_distributions():
    k = st.action_kernel(0.3)
    assert np.allclose(k.sum(axis=1), 1.0)
    assert np.allclose(np.diag(k), 0.7) and np.allclose(k[~np.eye(4, dtype=bool)], 0.1)
    assert np.array_equal(st.action_kernel(0.0), np.eye(4))


@pytest.mark.parametrize("gamma", [0.9, 1.0])
@pytest.mark.parametrize("terrain", [SMALL, discrete()], ids=["small", "discrete"])
def test_slip_zero_is_the_deterministic_oracle_exactly(terrain, gamma):
    model = build_model(terrain)
    det = value_iteration(model, gamma)
    sto = st.value_iteration(model, gamma, 0.0)
    assert np.array_equal(sto.q, det.q) and sto.iterations == det.iterations and sto.value == det.value
    me = solve(terrain).min_energy
    path = st.evaluate_actions(model, st.path_actions(model, me.path), 0.0)
    assert (path.success, path.hazard, path.unfinished, path.steps) == (1.0, 0.0, 0.0, me.steps)
    assert path.energy == pytest.approx(me.energy, abs=1e-12)
    if gamma == 1.0:  # the γ = 1 optimal policy is a min-energy path, and a shortest one among them
        best = st.evaluate_policy(model, sto.policy, 0.0)
        assert (best.success, best.steps) == (1.0, me.steps)
        assert best.energy == pytest.approx(me.energy, abs=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_slip_zero_matches_on_random_maps(seed):
    rng = np.random.default_rng(seed)
    t = Terrain(random_levels(rng, 5, 6, spread=1), (0, 0), (5, 4))
    model = build_model(t, Rewards(walk=-0.01), "hazard")
    assert np.array_equal(st.value_iteration(model, 0.95, 0.0).q, value_iteration(model, 0.95).q)


def test_stochastic_optimum_beats_the_deterministic_plan_under_slip():
    # The slip-aware policy must do at least as well (in expected γ = 1 return) as the
    # deterministic optimum's greedy policy when both are scored exactly under slip.
    model = build_model(SMALL)
    slip = 0.25
    sto = st.value_iteration(model, 1.0, slip)
    naive = st.value_iteration(model, 1.0, 0.0).policy
    a, b = st.evaluate_policy(model, sto.policy, slip), st.evaluate_policy(model, naive, slip)
    assert a.expected_return >= b.expected_return - 1e-9
    # and its value at the start is the expected return of following it (long horizon)
    assert st.evaluate_policy(model, sto.policy, slip, max_steps=5000).expected_return == pytest.approx(
        sto.value, abs=1e-6)


@pytest.mark.parametrize("gamma", [0.9, 1.0])
def test_exact_outcome_matches_monte_carlo(gamma):
    model = build_model(SMALL)
    slip = 0.25
    policy = st.value_iteration(model, gamma, slip).policy
    exact = st.evaluate_policy(model, policy, slip, max_steps=60, gamma=gamma)
    mc = st.monte_carlo(model, slip, 20000, seed=1, policy=policy, max_steps=60, gamma=gamma)
    assert 0.0 < exact.hazard < 1.0 and 0.0 < exact.success < 1.0  # both outcomes are possible
    for key in ("success", "hazard", "energy", "steps", "expected_return"):
        assert _close(getattr(exact, key), getattr(mc, key), mc.stderr[key]), key
    assert _close(exact.energy_if_success, mc.energy_if_success, mc.stderr["energy_if_success"])
    assert exact.success + exact.hazard + exact.unfinished == pytest.approx(1.0, abs=1e-12)


def test_open_loop_path_matches_monte_carlo():
    model = build_model(SMALL)
    actions = st.path_actions(model, solve(SMALL).min_energy.path)
    exact = st.evaluate_actions(model, actions, 0.2)
    mc = st.monte_carlo(model, 0.2, 20000, seed=2, actions=actions)
    assert exact.unfinished > 0.1  # a blind path often ends off its route, short of the goal
    for key in ("success", "hazard", "energy", "steps"):
        assert _close(getattr(exact, key), getattr(mc, key), mc.stderr[key]), key


def test_environment_with_slip_matches_the_stochastic_oracle():
    """The TorchRL environment's own slip draws, driven by the oracle's policy, give the oracle's
    success probability and expected energy."""
    slip, horizon, n = 0.25, 40, 20000
    model = build_model(SMALL)
    policy = st.value_iteration(model, 0.9, slip).policy
    exact = st.evaluate_policy(model, policy, slip, max_steps=horizon)
    env = HopperEnv(SMALL, num_envs=n, slip=slip, seed=3, max_steps=10_000)
    env.reset()
    table = torch.as_tensor(policy)
    alive = torch.ones(n, dtype=torch.bool)
    goal = torch.zeros(n, dtype=torch.bool)
    energy = torch.zeros(n, dtype=torch.float64)
    goal_index = SMALL.index(SMALL.goal)
    for _ in range(horizon):
        out = env.step(TensorDict({"action": table[env.state]}, batch_size=[n]))["next"]
        r = out["reward"].squeeze(-1).double()
        term = out["terminated"].squeeze(-1)
        arrived = term & (env.state == goal_index)
        hazard = term & ~arrived
        energy += torch.where(alive & ~hazard, -(r - 10.0 * arrived), torch.zeros_like(r))
        goal |= alive & arrived
        alive &= ~term
    p = goal.double().mean().item()
    se_p = (p * (1 - p) / n) ** 0.5
    assert _close(exact.success, p, se_p)
    se_e = (energy.std() / n**0.5).item()
    assert _close(exact.energy, energy.mean().item(), se_e)


def test_environment_slip_frequency():
    flat = Terrain(np.zeros((5, 5), dtype=np.int64), (2, 2), (0, 0))
    n, slip, rounds = 10000, 0.3, 10
    env = HopperEnv(flat, num_envs=n, slip=slip, seed=0)
    env.reset()
    centre = flat.index((2, 2))
    counts = np.zeros(4)
    # landing cell -> executed action, from the centre of a flat map (every move is a walk)
    landing = {flat.index((2, 1)): 0, flat.index((2, 3)): 1, flat.index((1, 2)): 2, flat.index((3, 2)): 3}
    for _ in range(rounds):
        env.state = torch.full((n,), centre)
        env.step(TensorDict({"action": torch.full((n,), 3)}, batch_size=[n]))
        counts += np.bincount([landing[s] for s in env.state.tolist()], minlength=4)
    freq = counts / (n * rounds)
    expected = np.array([slip / 3, slip / 3, slip / 3, 1 - slip])
    se = np.sqrt(expected * (1 - expected) / (n * rounds))
    assert np.all(np.abs(freq - expected) <= Z * se), freq


def test_no_slip_draws_nothing_and_steps_deterministically():
    t = discrete()
    env = HopperEnv(t, num_envs=64, seed=5)
    env.reset()
    before = env.rng.get_state().clone()
    action = torch.randint(0, 4, (64,), generator=torch.Generator().manual_seed(0))
    expected, _, _ = env.transition(env.state, action)
    out = env.step(TensorDict({"action": action}, batch_size=[64]))["next"]
    assert torch.equal(env.rng.get_state(), before)  # the generator was not touched
    assert torch.equal(env.state, expected) and out["cell"].shape == (64, 2)


def test_slip_is_validated():
    with pytest.raises(HopperError, match=r"env.slip must be in \[0, 1\)"):
        HopperEnv(SMALL, slip=1.0)
    with pytest.raises(HopperError, match=r"env.slip must be in \[0, 1\)"):
        st.action_kernel(-0.1)
    for bad in ("-0.1", "1.0", "1.5"):
        with pytest.raises(HopperError, match=r"env.slip must be in \[0, 1\)"):
            validate(compose_cfg(f"env.slip={bad}"))
    validate(compose_cfg("env.slip=0.2"))


def test_plan_prints_the_stochastic_oracle_only_with_slip(tmp_path):
    from hopper_rl.plan import plan

    path = tmp_path / "small.csv"
    path.write_text("\n".join(",".join(str(v) for v in row) for row in LEVELS))
    small = ["terrain=file", f"terrain.path={path}", "terrain.start=[0,3]", "terrain.goal=[4,0]"]
    base = plan(compose_cfg(*small, config_name="plan"))
    out = plan(compose_cfg(*small, "env.slip=0.25", "env.max_steps=60", config_name="plan"))
    assert "stochastic" not in base and {k: out[k] for k in base} == base
    model = build_model(SMALL)
    sto = out["stochastic"]
    best = st.value_iteration(model, 1.0, 0.25)
    assert sto["min_energy"]["value"] == best.value
    assert sto["min_energy"]["optimal_policy"]["success"] == st.evaluate_policy(model, best.policy, 0.25, 60).success
    disc = st.value_iteration(model, 0.9, 0.25)
    assert sto["discounted"]["value"] == disc.value
    assert sto["discounted"]["optimal_policy"]["expected_return"] == st.evaluate_policy(
        model, disc.policy, 0.25, 60, gamma=0.9).expected_return
    # the slip-aware policy is at least as good as replanning with the deterministic optimum
    assert (sto["min_energy"]["optimal_policy"]["expected_return"]
            >= sto["min_energy"]["deterministic_policy"]["expected_return"] - 1e-9)


def test_score_a_learned_policy_from_its_q_table():
    """A Q table's greedy policy (here the slip-aware optimum's own Q, so its argmax may differ from
    the tie-broken policy only among equal values) is scored exactly and by Monte-Carlo."""
    model = build_model(SMALL)
    best = st.value_iteration(model, 0.9, 0.2)
    policy = st.greedy_policy(best.q)
    assert np.allclose(best.q[np.arange(len(policy)), policy], best.q.max(axis=1))
    score = st.score_policy(model, policy, 0.2, max_steps=60, gamma=0.9, episodes=20000, seed=4)
    exact, mc = score["exact"], score["monte_carlo"]
    for key in ("success", "energy", "expected_return"):
        assert _close(exact[key], mc[key], mc["stderr"][key]), key
    assert score["optimal"]["expected_return"] >= exact["expected_return"] - 1e-9
    # a worse policy (always 'up') scores worse than the optimum, exactly
    up = st.score_policy(model, np.zeros(len(policy), dtype=np.int64), 0.2, max_steps=60, gamma=0.9,
                         episodes=100, seed=0)
    assert up["exact"]["expected_return"] < score["optimal"]["expected_return"]


def test_evaluate_scores_a_trained_greedy_policy_under_slip(tmp_path):
    """hopper_rl.evaluate adds the stochastic score only under slip, for the checkpoint's own greedy
    policy: its exact outcome is the oracle's for the network's argmax policy."""
    from helpers import TINY

    from hopper_rl.evaluate import evaluate
    from hopper_rl.terrain import make_terrain
    from hopper_rl.train.engine import train

    small = ["collector.total_frames=120", "agent.learning_starts=40", "eval.every_frames=40"]
    train(compose_cfg("agent=dqn", "replay=uniform", *TINY, *small, "env.slip=0.3"), tmp_path)
    ckpt = tmp_path / "checkpoint.pt"
    plain = evaluate(compose_cfg(f"checkpoint={ckpt}", "slip=0.0", config_name="evaluate"), False)
    assert "stochastic" not in plain
    out = evaluate(compose_cfg(f"checkpoint={ckpt}", "slip_episodes=500", config_name="evaluate"), False)
    sto = out["stochastic"]
    assert sto["slip"] == 0.3 and sto["monte_carlo"]["episodes"] == 500  # the checkpoint's env.slip
    cfg = compose_cfg(*TINY)
    model = build_model(make_terrain(cfg.terrain))
    # the network's greedy policy, rebuilt from the checkpoint the same way evaluate does
    from hopper_rl.evaluate import _network
    from hopper_rl.train.checkpoint import load_checkpoint

    _, qnet = _network(load_checkpoint(ckpt), model.next_state.shape[0], 8)
    env = HopperEnv(make_terrain(cfg.terrain))
    policy = st.greedy_policy(qnet(env.observations).detach().numpy())
    exact = st.evaluate_policy(model, policy, 0.3, int(cfg.env.max_steps), gamma=0.9)
    assert sto["exact"]["success"] == exact.success and sto["exact"]["energy"] == exact.energy
    mc = sto["monte_carlo"]
    assert _close(sto["exact"]["steps"], mc["steps"], mc["stderr"]["steps"])
