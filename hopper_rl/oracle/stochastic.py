"""The exact oracle for stochastic transitions (Eq. 3, ``env.slip``), and Monte-Carlo checks of it.

The slip model is the environment's (:class:`~hopper_rl.env.hopper_env.HopperEnv`): the chosen
action ``a`` is executed with probability ``1 - slip``, each of the three other actions with
probability ``slip / 3``; the executed action's move, reward and termination then apply, as in the
deterministic model (:class:`~hopper_rl.oracle.graph.Model`).

- :func:`value_iteration` — ``Q*(s, a) = Σ_a' K(a, a') [r(s, a') + γ (1 - term(s, a')) V*(s'(a'))]``,
  the expected discounted return of the stochastic MDP. ``slip = 0`` gives exactly (bit for bit)
  :func:`hopper_rl.oracle.discounted.value_iteration`'s ``Q``. For the mission's min-energy objective
  use ``gamma = 1``: the expected undiscounted Table 1 return ``10 P(goal) - 5 P(hazard) - E[energy]``,
  which at ``slip = 0`` is ``10 - min energy``.
- :func:`evaluate_policy` / :func:`evaluate_actions` — the exact success probability, hazard
  probability, expected energy, steps and return of a closed-loop policy (one action per cell,
  e.g. a trained agent's greedy policy) or of an open-loop action sequence (a planned path executed
  blindly), within the episode cap ``max_steps``, by propagating the state distribution.
- :func:`monte_carlo` — the same quantities by sampling episodes, an independent implementation
  (numpy, its own seeded generator) for tests and for scoring a learned policy.

Energy counts the executed moves' costs (minus their walk/roll/hop rewards, as for a path); a move
into a hazard costs no energy but ends the mission (``hazard``). Episodes still running at the cap
are ``unfinished``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from hopper_rl.env.rules import NUM_ACTIONS, MoveKind
from hopper_rl.errors import HopperError
from hopper_rl.oracle.discounted import TOL
from hopper_rl.oracle.graph import Model, move_between
from hopper_rl.terrain import Cell


def check_slip(slip: float) -> float:
    slip = float(slip)
    if not 0.0 <= slip < 1.0:
        raise HopperError(f"env.slip must be in [0, 1), got {slip}")
    return slip


def action_kernel(slip: float) -> np.ndarray:
    """``K[a, a']``: the probability that choosing ``a`` executes ``a'`` (rows sum to 1)."""
    slip = check_slip(slip)
    k = np.full((NUM_ACTIONS, NUM_ACTIONS), slip / (NUM_ACTIONS - 1))
    np.fill_diagonal(k, 1.0 - slip)
    return k


def _mix(per_executed: np.ndarray, slip: float) -> np.ndarray:
    """``Σ_a' K(a, a') x[s, a']`` for every ``(s, a)``. Written as ``(1 - slip) x + slip/3 (Σx - x)`` so
    that ``slip = 0`` returns ``x`` exactly (``1.0 * x + 0.0 * y``), not a rounding of it."""
    rest = per_executed.sum(axis=1, keepdims=True) - per_executed
    return (1.0 - slip) * per_executed + (slip / (NUM_ACTIONS - 1)) * rest


def move_energy(model: Model) -> np.ndarray:
    """``(S, 4)`` energy of each executed move: minus its own reward (goal reward removed); 0 for a
    hazard (the mission ends there)."""
    own = model.reward - np.where(model.reached_goal, model.rewards.goal, 0.0)
    return np.where(model.kind == int(MoveKind.HAZARD), 0.0, -own)


@dataclass(frozen=True)
class StochasticSolution:
    slip: float
    gamma: float
    value: float  # V*(start)
    q: np.ndarray  # (S, 4) expected return of choosing a in s, then acting optimally
    policy: np.ndarray  # (S,) an optimal action per cell (ties: fewest expected steps, then action order)
    iterations: int

    @property
    def v(self) -> np.ndarray:
        return self.q.max(axis=1)


def value_iteration(model: Model, gamma: float, slip: float, max_iterations: int | None = None,
                    tie_horizon: int = 1000) -> StochasticSolution:
    """Value iteration on the stochastic MDP; the same sweeps, tolerance and goal rule as the
    deterministic :func:`~hopper_rl.oracle.discounted.value_iteration`."""
    if not 0 < gamma <= 1:
        raise HopperError(f"agent.gamma must be in (0, 1], got {gamma}")
    slip = check_slip(slip)
    n = model.next_state.shape[0]
    goal = model.terrain.index(model.terrain.goal)
    cont = np.where(model.terminal, 0.0, gamma)
    v = np.zeros(n)
    limit = max_iterations or 200_000
    for it in range(1, limit + 1):  # noqa: B007 (it is reported)
        q = _mix(model.reward + cont * v[model.next_state], slip)
        new_v = q.max(axis=1)
        new_v[goal] = 0.0
        if np.max(np.abs(new_v - v)) <= TOL:
            v = new_v
            break
        v = new_v
    else:
        raise HopperError(f"stochastic value iteration did not converge in {limit} iterations "
                          f"(γ={gamma}, slip={slip})")
    q = _mix(model.reward + cont * v[model.next_state], slip)
    q[goal] = 0.0
    policy = _tie_broken_policy(model, q, slip, tie_horizon)
    start = model.terrain.index(model.terrain.start)
    return StochasticSolution(slip, float(gamma), float(q[start].max()), q, policy, it)


def _tie_broken_policy(model: Model, q: np.ndarray, slip: float, horizon: int) -> np.ndarray:
    """Among each cell's optimal actions (within 1e-9), the one with the fewest expected steps to
    the end of the episode (``horizon``-step lookahead), then the first in action order.

    Needed because with free walking many actions tie (γ = 1, or the zero-value wandering of
    γ < 1), and a plain argmax can then walk in circles. At ``slip = 0`` the steps are the
    breadth-first distances over optimal moves, as in the deterministic oracle's greedy path."""
    optimal = q >= q.max(axis=1, keepdims=True) - 1e-9
    cont = ~model.terminal
    steps = np.zeros(q.shape[0])
    for _ in range(horizon):
        sq = _mix(1.0 + np.where(cont, steps[model.next_state], 0.0), slip)
        new = np.where(optimal, sq, np.inf).min(axis=1)
        if np.array_equal(new, steps):
            break
        steps = new
    sq = _mix(1.0 + np.where(cont, steps[model.next_state], 0.0), slip)
    return np.where(optimal, sq, np.inf).argmin(axis=1).astype(np.int64)


@dataclass(frozen=True)
class Outcome:
    """What a policy does from the start cell within ``max_steps`` (exact, or a Monte-Carlo mean)."""

    success: float  # P(reach the goal)
    hazard: float  # P(end in a hazard)
    unfinished: float  # P(still going at the cap)
    energy: float  # E[energy spent]
    energy_if_success: float | None  # E[energy | reached the goal]; None if P(goal) = 0
    steps: float  # E[steps]
    expected_return: float  # E[Σ γ^t r_t]
    gamma: float
    episodes: int | None = None  # Monte-Carlo only
    stderr: dict[str, float] | None = None  # Monte-Carlo only: standard errors of the means

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _check_policy(model: Model, policy: np.ndarray) -> np.ndarray:
    policy = np.asarray(policy, dtype=np.int64).reshape(-1)
    if policy.shape[0] != model.next_state.shape[0] or policy.min() < 0 or policy.max() >= NUM_ACTIONS:
        raise HopperError(f"a policy gives one action 0..3 per cell ({model.next_state.shape[0]} cells)")
    return policy


def _propagate(model: Model, actions_at, steps: int, slip: float, gamma: float) -> Outcome:
    n = model.next_state.shape[0]
    k = action_kernel(slip)
    energy_cost = move_energy(model)
    start = model.terrain.index(model.terrain.start)
    mass = np.zeros(n)
    mass[start] = 1.0
    e_mass = np.zeros(n)  # E[energy so far; alive in s]
    success = hazard = energy = exp_steps = ret = success_energy = 0.0
    rows = np.arange(n)
    for t in range(steps):
        alive = mass.sum()
        if alive <= 0.0:
            break
        exp_steps += float(alive)
        w = mass[:, None] * k[actions_at(t)]  # (S, 4) probability of executing a' in s now
        we = e_mass[:, None] * k[actions_at(t)] + w * energy_cost
        nxt = model.next_state[rows]
        energy += float((w * energy_cost).sum())
        ret += gamma**t * float((w * model.reward).sum())
        goal = model.reached_goal
        success += float(w[goal].sum())
        success_energy += float(we[goal].sum())
        hazard += float(w[model.terminal & ~goal].sum())
        go = ~model.terminal
        mass = np.bincount(nxt[go], weights=w[go], minlength=n)
        e_mass = np.bincount(nxt[go], weights=we[go], minlength=n)
    unfinished = float(mass.sum())
    return Outcome(success, hazard, unfinished, energy,
                   success_energy / success if success > 0 else None, exp_steps, ret, float(gamma))


def evaluate_policy(model: Model, policy: np.ndarray, slip: float, max_steps: int = 1000,
                    gamma: float = 1.0) -> Outcome:
    """Exact outcome of the closed-loop ``policy`` (an action per flat cell) from the start."""
    policy = _check_policy(model, policy)
    return _propagate(model, lambda t: policy, int(max_steps), check_slip(slip), gamma)


def path_actions(model: Model, path: list[Cell]) -> np.ndarray:
    """The action sequence that walks ``path`` (feasible moves only)."""
    t = model.terrain
    actions = []
    for a_cell, b_cell in zip(path, path[1:], strict=False):
        a = move_between(model, t.index(tuple(a_cell)), t.index(tuple(b_cell)))
        if a is None:
            raise HopperError(f"path step {list(a_cell)} -> {list(b_cell)} is not a feasible move")
        actions.append(a)
    return np.array(actions, dtype=np.int64)


def evaluate_actions(model: Model, actions: np.ndarray, slip: float, gamma: float = 1.0) -> Outcome:
    """Exact outcome of executing the action sequence blindly (open loop, e.g. a planned path):
    whatever cell a slip led to, step ``t`` takes ``actions[t]``; at the end of the sequence an
    episode that has not ended is ``unfinished``."""
    actions = np.asarray(actions, dtype=np.int64)
    n = model.next_state.shape[0]
    return _propagate(model, lambda t: np.full(n, actions[t]), len(actions), check_slip(slip), gamma)


def monte_carlo(model: Model, slip: float, episodes: int, seed: int, *, policy: np.ndarray | None = None,
                actions: np.ndarray | None = None, max_steps: int = 1000, gamma: float = 1.0) -> Outcome:
    """Sample ``episodes`` rollouts of a closed-loop ``policy`` or an open-loop ``actions`` sequence
    (exactly one of them) under the slip model, with ``numpy.random.default_rng(seed)``."""
    if (policy is None) == (actions is None):
        raise HopperError("monte_carlo needs exactly one of policy= or actions=")
    slip = check_slip(slip)
    rng = np.random.default_rng(seed)
    if policy is not None:
        policy = _check_policy(model, policy)
        horizon = int(max_steps)
    else:
        actions = np.asarray(actions, dtype=np.int64)
        horizon = len(actions)
    energy_cost = move_energy(model)
    state = np.full(episodes, model.terrain.index(model.terrain.start))
    alive = np.ones(episodes, bool)
    goal = np.zeros(episodes, bool)
    hazard = np.zeros(episodes, bool)
    energy = np.zeros(episodes)
    steps = np.zeros(episodes)
    ret = np.zeros(episodes)
    for t in range(horizon):
        if not alive.any():
            break
        idx = np.nonzero(alive)[0]
        s = state[idx]
        a = policy[s] if policy is not None else np.full(len(idx), actions[t])
        slipped = rng.random(len(idx)) < slip
        a = np.where(slipped, (a + rng.integers(1, NUM_ACTIONS, len(idx))) % NUM_ACTIONS, a)
        energy[idx] += energy_cost[s, a]
        ret[idx] += gamma**t * model.reward[s, a]
        steps[idx] += 1
        state[idx] = model.next_state[s, a]
        done = model.terminal[s, a]
        goal[idx[done & model.reached_goal[s, a]]] = True
        hazard[idx[done & ~model.reached_goal[s, a]]] = True
        alive[idx[done]] = False

    def se(x: np.ndarray) -> float:
        return float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")

    succ = goal.astype(float)
    return Outcome(
        float(succ.mean()), float(hazard.mean()), float(alive.mean()), float(energy.mean()),
        float(energy[goal].mean()) if goal.any() else None, float(steps.mean()), float(ret.mean()),
        float(gamma), episodes,
        {"success": se(succ), "hazard": se(hazard.astype(float)), "energy": se(energy),
         "energy_if_success": se(energy[goal]) if goal.sum() > 1 else float("nan"),
         "steps": se(steps), "expected_return": se(ret)},
    )


def summary(model: Model, gamma: float, slip: float, max_steps: int = 1000) -> dict[str, Any]:
    """What ``python -m hopper_rl.plan env.slip=p`` prints under ``"stochastic"``: for the
    min-energy objective (γ = 1) the slip-aware optimal policy's outcome and value, the
    deterministic optimum's policy (replanning from wherever a slip leads, as if there were none)
    and its path executed blindly; for the discounted objective (``gamma``) the optimal value and
    its policy's outcome. Outcomes within ``max_steps`` (the episode cap)."""
    from hopper_rl.oracle.min_energy import min_energy_path

    slip = check_slip(slip)
    best = value_iteration(model, 1.0, slip)
    naive = value_iteration(model, 1.0, 0.0).policy
    me = min_energy_path(model)
    disc = value_iteration(model, gamma, slip)
    keep = ("success", "hazard", "unfinished", "energy", "energy_if_success", "steps", "expected_return")

    def brief(o: Outcome) -> dict[str, Any]:
        return {k: getattr(o, k) for k in keep}

    return {
        "slip": slip,
        "max_steps": int(max_steps),
        "min_energy": {
            "value": best.value,
            "optimal_policy": brief(evaluate_policy(model, best.policy, slip, max_steps)),
            "deterministic_policy": brief(evaluate_policy(model, naive, slip, max_steps)),
            "path_open_loop": None if me is None
            else brief(evaluate_actions(model, path_actions(model, me.path), slip)),
        },
        "discounted": {
            "gamma": float(gamma), "value": disc.value,
            "optimal_policy": brief(evaluate_policy(model, disc.policy, slip, max_steps, gamma=gamma)),
        },
    }


def greedy_policy(q: np.ndarray) -> np.ndarray:
    """The greedy policy of a ``(S, 4)`` Q table (first maximum, as ``argmax`` in a rollout)."""
    return np.asarray(q).argmax(axis=1).astype(np.int64)


def score_policy(model: Model, policy: np.ndarray, slip: float, max_steps: int = 1000, gamma: float = 1.0,
                 episodes: int = 2000, seed: int = 0) -> dict[str, Any]:
    """A (learned) policy scored under slip: its exact outcome (:func:`evaluate_policy`), a
    Monte-Carlo estimate of it with standard errors (:func:`monte_carlo`), and the slip-aware
    optimum's exact outcome for the same objective (``gamma``) beside them."""
    best = value_iteration(model, gamma, slip)
    return {
        "slip": check_slip(slip), "gamma": float(gamma), "max_steps": int(max_steps),
        "exact": evaluate_policy(model, policy, slip, max_steps, gamma).to_json(),
        "monte_carlo": monte_carlo(model, slip, episodes, seed, policy=policy, max_steps=max_steps,
                                   gamma=gamma).to_json(),
        "optimal": evaluate_policy(model, best.policy, slip, max_steps, gamma).to_json(),
    }
