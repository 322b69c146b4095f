"""Can the paper's Q network represent the answer at all? (issue 22 §1, the part without RL)

For each map, the oracle's exact Q* of the discounted MDP (γ from the config) is the regression
target for the paper's network (``make_qnet`` with the config's agent: 2 x 15 ReLU, TorchRL's
mean-subtracted dueling head) on the config's observation (``vertices``): full-batch MSE over all
4 actions of every cell but the goal (nobody acts there), Adam, an lr sweep, several seeds, and a
plateau rule (lr / 10 twice, then stop). No exploration, no bootstrapping, no replay: if this
supervised fit gives no greedy policy that reaches the goal, DQN, which approaches the same target
only through noisy TD targets on the states it visits, has no such fit to converge to (with every
cell weighted equally; a fit weighted like DQN's replay is not tested here).

The same fit is repeated with 2 x 30, 3 x 15 and a plain (non-dueling) 2 x 15 head. Part 2 reads
the action gaps of Q* along the optimal routes and sets the best fit's errors against them.

    python experiments/mechanism/representability.py [--maps discrete terrainA terrainB]
        [--restarts 10] [--steps 8000] [--patience 1000] [--lrs 1e-2 3e-3 1e-3]
        [--archs 2x15 2x30 3x15 2x15-plain] [--long-steps 50000]
        [--observations vertices rectangle relative] [--objectives paper g1 g0.99-goal1 g0.99]
        [--smallest] [--no-figures] [--json NAME] [--md PATH]

(the defaults are the committed run: see README.md for its cost and why 8000 steps). The other
position-only observations and the objectives a repaired agent would learn (issue 22 §4: γ and
``agent.learning_reward``, :data:`OBJECTIVES`) are fitted the same way; wider nets are just
``--archs 2x64 2x128 2x256``. ``--smallest`` stops each map at its first solved arch.

Writes ``results/representability.json``, ``representability.md`` and the figures in ``results/``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf
from torch import nn
from torchrl.modules import MLP
from torchrl.modules.models import DuelingMlpDQNet

from hopper_rl.agents import make_qnet
from hopper_rl.agents.learning import learning_rewards
from hopper_rl.agents.networks import EncodedQNet, PaperDuelingMlpDQNet, count_height_levels
from hopper_rl.config import CONFIG_DIR
from hopper_rl.env import make_env, make_rewards
from hopper_rl.env.hopper_env import HopperEnv
from hopper_rl.env.rules import Rewards
from hopper_rl.oracle import Model, build_model, min_energy_path, path_energy, reachable_states, value_iteration
from hopper_rl.oracle.discounted import DiscountedSolution
from hopper_rl.oracle.graph import move_between
from hopper_rl.oracle.min_energy import MinEnergyPath
from hopper_rl.search import OBJECTIVES as SEARCH_OBJECTIVES
from hopper_rl.terrain import Terrain, make_terrain
from hopper_rl.train.evaluation import greedy_q_table, greedy_rollout

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
MAPS = ("discrete", "terrainA", "terrainB")
ARCHS = ("2x15", "2x30", "3x15", "2x15-plain")
LRS = (1e-2, 3e-3, 1e-3)
TIE = 1e-9  # an action is optimal when its Q* is within this of the best (the oracle's own tie rule)


# -- the problem: a map, its observation table and its exact Q* ------------------------------------
@dataclass
class Problem:
    name: str
    terrain: Terrain
    env: HopperEnv
    model: Model
    gamma: float
    discounted: DiscountedSolution
    min_energy: MinEnergyPath | None
    rows: np.ndarray  # the cells fitted: every cell but the goal
    reachable: np.ndarray  # of ``rows``: reachable from the start by feasible moves
    agent: DictConfig = field(repr=False)
    # the rewards Q* is computed from when the agent learns from its own (agent.learning_reward);
    # None: the environment's. ``model`` keeps the environment's rewards either way, since energies
    # and the min-energy optimum are always the scored env.reward's
    learning: Rewards | None = None
    map: str = ""  # the +exp name, the observation and the objective, apart (``name`` joins them)
    observation: str = "vertices"
    objective: str = "paper"

    @property
    def q_star(self) -> np.ndarray:
        return self.discounted.q

    @property
    def optimal(self) -> np.ndarray:
        """(S, 4) mask of Q*'s optimal actions (ties within :data:`TIE`)."""
        q = self.q_star
        return q >= q.max(axis=1, keepdims=True) - TIE


def make_problem(name: str, terrain: Terrain, rewards: Rewards, gamma: float, off_map: str,
                 env: HopperEnv, agent: DictConfig, learning: Rewards | None = None) -> Problem:
    """The oracle's exact solution of the discounted MDP the agent learns (value iteration to 1e-12):
    on ``learning`` (its learning reward) if given, else on the environment's ``rewards``."""
    model = build_model(terrain, rewards, off_map)
    target = model if learning is None else build_model(terrain, learning, off_map)
    disc = value_iteration(target, gamma)
    goal = terrain.index(terrain.goal)
    rows = np.array([s for s in range(terrain.levels.size) if s != goal])
    reach = reachable_states(model)
    return Problem(name, terrain, env, model, gamma, disc, min_energy_path(model), rows,
                   np.array([s in reach for s in rows]), agent, learning, name)


# The objectives a repaired agent could learn (issue 22 §4), as the Hydra overrides that set them:
# what the agent learns from (agent.learning_reward, γ), never env.reward. Both have the min-energy
# route as their exact optimum on all seven experiments (checked with the oracle); the pilot in
# experiments/repaired/ trains the same two.
OBJECTIVES: dict[str, list[str]] = {
    "paper": [],  # the config's: γ 0.9 on the environment's reward
    # γ = 1 on minus the energy, a 0.001 step cost (wandering is worse than any route), goal 10:
    # Q* = 10 - cost to go, so its action gaps do not shrink with the distance to the goal
    "g1": ["agent.gamma=1.0", "agent.learning_reward={move_scale:1.0,step_cost:0.001,goal:10.0,hazard:-5.0}"],
    # γ = 0.99 with a goal of 1: small enough that no saved step pays for a roll on these maps
    "g0.99-goal1": ["agent.gamma=0.99",
                    "agent.learning_reward={move_scale:1.0,step_cost:0.0,goal:1.0,hazard:-5.0}"],
    # the search's two objectives of the Fourier candidate, taken from it (why each: its comments)
    "g1x10": SEARCH_OBJECTIVES["g1x10"],
    "g098x10": SEARCH_OBJECTIVES["g098x10"],
    "g0.99": ["agent.gamma=0.99"],  # γ alone, the environment's reward (not min-energy on A and B)
}


def load_problem(exp: str, observation: str | None = None, objective: str = "paper") -> Problem:
    """``+exp=NAME`` composed as the entry points compose it, built with the repo's factories;
    ``observation`` sets env.observation, ``objective`` one of :data:`OBJECTIVES`."""
    overrides = [f"+exp={exp}", "progress=false", "record.mode=off", *OBJECTIVES[objective]]
    if observation is not None:
        overrides.append(f"env.observation={observation}")
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    terrain = make_terrain(cfg.terrain)
    env = make_env(cfg.env, terrain, seed=0)
    rewards = make_rewards(cfg.env.reward)
    obs = str(cfg.env.observation)
    # the default run keeps its rows' names (the map alone); a variant's name says which it is
    name = exp if (observation is None and objective == "paper") else f"{exp} · {obs} · {objective}"
    p = make_problem(name, terrain, rewards, float(cfg.agent.gamma), str(cfg.env.off_map), env, cfg.agent,
                     learning_rewards(rewards, cfg.agent))
    p.map, p.observation, p.objective = exp, obs, objective
    return p


def agent_variant(agent: DictConfig, arch: str) -> DictConfig:
    """``LxW`` hidden layers of W units with the config's head, ``LxW-plain`` without the dueling head."""
    m = re.fullmatch(r"(\d+)x(\d+)(-plain)?(?:-f(\d+))?", arch)
    if not m:
        raise ValueError(f"arch must look like 2x15, 2x15-plain or 2x15-f6 (6 Fourier octaves), got {arch!r}")
    out = OmegaConf.create(OmegaConf.to_container(agent, resolve=True))
    out.hidden = [int(m.group(2))] * int(m.group(1))
    out.layers_per_levels = None  # the layer count is the one asked for
    if m.group(3):
        out.dueling = False
    out.fourier_octaves = int(m.group(4) or 0)  # agent.fourier_octaves: the fixed input encoding
    return out


# -- K networks of make_qnet's shape, evaluated as stacked tensors -------------------------------------
class Stack:
    """K networks built by ``make_qnet`` (each under its own seed, as the training engines seed
    them), their weights stacked in ``nn.Linear``'s own ``[K, out, in]`` layout, so one ``baddbmm``
    per layer runs them all on activations laid out ``[K, units, cells]``.

    Why this layout and not ``torch.func.vmap`` over the modules: measured here (CPU time, one
    thread, the 899 cells of a 30 x 30 map) vmap is 2-3x slower per network, and cells-first
    activations ``[K, cells, units]`` 1.6x slower, at these layer sizes. Fidelity is checked
    instead: :meth:`write_back` puts the weights into the ``make_qnet`` modules and :func:`fit`
    compares their own forward with the stacked one."""

    def __init__(self, nets: list[nn.Module]) -> None:
        self.nets = nets
        # agent.fourier_octaves: the same fixed encoding in front of every body (no parameters)
        self.encoding = nets[0].encoding if isinstance(nets[0], EncodedQNet) else None
        if self.encoding is not None:
            nets = [n.body for n in nets]
        first = nets[0]
        if isinstance(first, DuelingMlpDQNet):
            self.form = "paper" if isinstance(first, PaperDuelingMlpDQNet) else "mean"
            hidden = [[m for m in net.features.modules() if isinstance(m, nn.Linear)] for net in nets]
            heads = [[m for part in (net.advantage, net.value) for m in part.modules() if isinstance(m, nn.Linear)]
                     for net in nets]
        elif isinstance(first, MLP):
            self.form = "plain"
            linears = [[m for m in net.modules() if isinstance(m, nn.Linear)] for net in nets]
            hidden = [lin[:-1] for lin in linears]
            heads = [lin[-1:] for lin in linears]
        else:
            raise TypeError(f"unsupported network {type(first).__name__}")
        if any(len(hd) != len(heads[0]) for hd in heads) or len(heads[0]) not in (1, 2):
            raise TypeError("expected one output layer (plain) or one advantage and one value layer (dueling)")
        self.hidden_mods, self.head_mods = hidden, heads
        self.layers: list[tuple[torch.Tensor, torch.Tensor]] = []
        for i in range(len(hidden[0])):
            w = torch.stack([h[i].weight.detach() for h in hidden]).clone().requires_grad_(True)
            b = torch.stack([h[i].bias.detach()[:, None] for h in hidden]).clone().requires_grad_(True)
            self.layers.append((w, b))
        # dueling: the advantage (4) and value (1) layers as one [K, 5, h] layer [A; V]
        w = torch.stack([torch.cat([m.weight.detach() for m in hd]) for hd in heads]).clone()
        b = torch.stack([torch.cat([m.bias.detach() for m in hd])[:, None] for hd in heads]).clone()
        self.layers.append((w.requires_grad_(True), b.requires_grad_(True)))
        if self.form == "plain":
            self.mix = None
        else:
            # Q = mix @ [A; V], linear: TorchRL's DuelingMlpDQNet V + A - mean(A), Eq. 14 as printed V + A
            eye = torch.eye(4)
            self.mix = torch.cat([eye - 0.25 if self.form == "mean" else eye, torch.ones(4, 1)], dim=1)

    @property
    def params(self) -> list[torch.Tensor]:
        return [t for layer in self.layers for t in layer]

    def forward_t(self, xt: torch.Tensor) -> torch.Tensor:
        """``xt [D, B]`` (the same cells for every network, one column per cell) -> ``Q [K, 4, B]``."""
        if self.encoding is not None:
            xt = self.encoding(xt.T).T.contiguous()
        h = xt.expand(len(self.nets), *xt.shape)
        for w, b in self.layers[:-1]:
            h = torch.relu(torch.baddbmm(b, w, h))
        w, b = self.layers[-1]
        if self.mix is not None:  # fold the combination into the last layer: a [4, 5] product, not [5, B]
            w, b = self.mix @ w, self.mix @ b
        return torch.baddbmm(b, w, h)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [B, D]`` -> ``Q [K, B, 4]``."""
        return self.forward_t(x.T.contiguous()).transpose(1, 2)

    @torch.no_grad()
    def write_back(self) -> None:
        """Copy the stacked weights into the ``make_qnet`` modules."""
        pairs = self.layers
        for k in range(len(self.nets)):
            for i, mod in enumerate(self.hidden_mods[k]):
                mod.weight.copy_(pairs[i][0][k])
                mod.bias.copy_(pairs[i][1][k, :, 0])
            w, b = pairs[-1][0][k], pairs[-1][1][k, :, 0]
            at = 0
            for mod in self.head_mods[k]:
                n = mod.out_features
                mod.weight.copy_(w[at:at + n])
                mod.bias.copy_(b[at:at + n])
                at += n


class Adam:
    """Adam (torch.optim.Adam's arithmetic, default betas and eps) with one learning rate per
    network: the lr sweep and the per-network plateau decay run in one stacked fit."""

    def __init__(self, params: list[torch.Tensor], lr: torch.Tensor, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8) -> None:
        self.params, self.lr, self.betas, self.eps, self.t = params, lr, betas, eps, 0
        self.m = [torch.zeros_like(p) for p in params]
        self.v = [torch.zeros_like(p) for p in params]

    @torch.no_grad()
    def step(self) -> None:
        self.t += 1
        b1, b2 = self.betas
        c1, c2 = 1 - b1 ** self.t, math.sqrt(1 - b2 ** self.t)
        for p, m, v in zip(self.params, self.m, self.v, strict=True):
            g = p.grad
            m.mul_(b1).add_(g, alpha=1 - b1)
            v.mul_(b2).addcmul_(g, g, value=1 - b2)
            lr = self.lr.view(-1, *([1] * (p.dim() - 1)))
            p.sub_(lr / c1 * m / (v.sqrt() / c2 + self.eps))


@dataclass
class Fit:
    seeds: list[int]
    lrs: list[float]
    mse: np.ndarray  # (K,) best full-batch MSE reached (its weights are the ones kept)
    steps: np.ndarray  # (K,) steps run until the network stopped (plateau after its decays) or the cap
    q: np.ndarray  # (K, S, 4) the kept networks' Q on every cell (the make_qnet modules' own forward)
    nets: list[nn.Module] = field(repr=False)
    curves: np.ndarray = field(repr=False)  # (K, checkpoints) MSE every ``curve_every`` steps
    curve_every: int = 100


def grid(seeds: list[int], lrs: list[float]) -> list[tuple[int, float]]:
    """Every (seed, lr) pair, lr-major."""
    return [(s, lr) for lr in lrs for s in seeds]


def fit(problem: Problem, agent: DictConfig, pairs: list[tuple[int, float]], max_steps: int = 8000,
        patience: int = 1000, rel_tol: float = 1e-3, decays: int = 2, curve_every: int = 100) -> Fit:
    """Regress ``make_qnet(agent)`` on Q* for every (seed, lr) of ``pairs`` at once: full batch, MSE
    over the 4 actions of every cell but the goal, Adam. A network whose loss has not improved by ``rel_tol`` (relative)
    for ``patience`` steps has its lr divided by 10, at most ``decays`` times; after that plateau it
    stops. The weights kept are those of the lowest loss seen."""
    obs = problem.env.observations
    xt = obs[torch.as_tensor(problem.rows)].T.contiguous()
    yt = torch.as_tensor(problem.q_star[problem.rows].T, dtype=torch.float32)  # [4, B]: cells last, as Stack
    obs_dim = obs.shape[1]
    levels = count_height_levels(problem.terrain.levels)
    nets = []
    for s, _ in pairs:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(s))  # the weights the training engines start seed s from
            nets.append(make_qnet(agent, obs_dim, problem.terrain.levels.size, height_levels=levels))
    stack = Stack(nets)
    k = len(pairs)
    lr = torch.tensor([p[1] for p in pairs], dtype=torch.float32)
    opt = Adam(stack.params, lr)
    best = torch.full((k,), math.inf)
    ref = torch.full((k,), math.inf)
    last = torch.zeros(k, dtype=torch.long)
    left = torch.full((k,), decays)
    active = torch.ones(k, dtype=torch.bool)
    stopped = torch.full((k,), max_steps)
    kept = [p.detach().clone() for p in stack.params]
    curves = []
    for step in range(max_steps):
        q = stack.forward_t(xt)
        loss = ((q - yt) ** 2).mean(dim=(1, 2))
        with torch.no_grad():
            better = loss < best
            if better.any():  # keep the weights that gave the lowest loss (before this step's update)
                best = torch.where(better, loss, best)
                for kp, p in zip(kept, stack.params, strict=True):
                    kp[better] = p.detach()[better]
            gained = loss < ref * (1 - rel_tol)
            ref = torch.where(gained, loss, ref)
            last = torch.where(gained, torch.full_like(last, step), last)
            plateau = active & (step - last >= patience)
            if plateau.any():
                stop = plateau & (left == 0)
                decay = plateau & (left > 0)
                active &= ~stop
                stopped = torch.where(stop, torch.full_like(stopped, step), stopped)
                lr = torch.where(decay, lr / 10, torch.where(stop, torch.zeros_like(lr), lr))
                opt.lr = lr
                left = left - decay.long()
                last = torch.where(plateau, torch.full_like(last, step), last)
                ref = torch.where(plateau, best, ref)
            if step % curve_every == 0:
                curves.append(loss.detach().clone())
            if not active.any():
                break
        for p in stack.params:
            p.grad = None
        loss.sum().backward()  # the sum: each network's gradient is exactly its own MSE's
        opt.step()
    with torch.no_grad():
        for p, kp in zip(stack.params, kept, strict=True):
            p.copy_(kp)
    stack.write_back()
    with torch.no_grad():
        q_stack = stack.forward(obs).numpy()
        q_mods = np.stack([greedy_q_table(net, problem.env).numpy() for net in nets])
    # the stacked forward must be make_qnet's network, not an approximation of it
    assert np.abs(q_stack - q_mods).max() < 1e-4 * max(1.0, np.abs(q_mods).max()), np.abs(q_stack - q_mods).max()
    return Fit([p[0] for p in pairs], [p[1] for p in pairs], best.numpy().astype(np.float64), stopped.numpy(),
               q_mods.astype(np.float64), nets, torch.stack(curves, 1).numpy(), curve_every)


# -- scoring a fitted Q table ----------------------------------------------------------------------------
def route(problem: Problem, path: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """``(state, action)`` along a cell path, the goal excluded."""
    t = problem.terrain
    out = []
    for a_cell, b_cell in zip(path, path[1:], strict=False):
        s = t.index(a_cell)
        out.append((s, move_between(problem.model, s, t.index(b_cell))))
    return out


def action_gap(q: np.ndarray, a: int) -> float:
    """Q(s, a) - max over the other actions: > 0 when ``a`` is the unique best, < 0 when it is not best."""
    return float(q[a] - np.delete(q, a).max())


def decision_gap(q: np.ndarray, optimal: np.ndarray) -> float | None:
    """V*(s) minus the best non-optimal action's Q*(s, ·): what a fit's errors must stay under
    (half of it, at most, on every action) for its greedy action to be optimal. Unlike
    :func:`action_gap` it is not 0 where two actions tie for best (plateau walking); ``None`` if all
    four actions are optimal."""
    if optimal.all():
        return None
    return float(q.max() - q[~optimal].max())


def gap_table(problem: Problem, path: list[tuple[int, int]] | None) -> list[dict[str, Any]]:
    """Per step of ``path``: steps to goal, the cell, the action the path takes, the gap of that
    action in Q*, and the gap of Q*'s best action (the two differ where the path's action is not
    discounted-optimal, as on a min-energy route)."""
    if path is None:
        return []
    steps = route(problem, path)
    rows = []
    for i, (s, a) in enumerate(steps):
        q = problem.q_star[s]
        top = np.sort(q)[::-1]
        rows.append({"to_goal": len(steps) - i, "cell": list(problem.terrain.cell(s)), "action": int(a),
                     "q_star": float(q[a]), "v_star": float(top[0]), "gap": action_gap(q, a),
                     "best_gap": float(top[0] - top[1]), "decision_gap": decision_gap(q, problem.optimal[s]),
                     "ties": int(problem.optimal[s].sum()), "optimal": bool(problem.optimal[s, a])})
    return rows


def score(problem: Problem, q: np.ndarray) -> dict[str, Any]:
    """A fitted Q table against Q*: errors, greedy agreement, the greedy rollout from the start, and
    its first wrong decision along the discounted-optimal route."""
    rows, qs = problem.rows, problem.q_star
    err = np.abs(q - qs)[rows]
    greedy = q.argmax(axis=1)
    agree = problem.optimal[np.arange(len(q)), greedy]
    roll = greedy_rollout(torch.as_tensor(q), problem.env, problem.gamma)
    out: dict[str, Any] = {
        "mse": float(((q - qs)[rows] ** 2).mean()),
        "max_abs_error": float(err.max()),
        "agree_all": float(agree[rows].mean()),
        "agree_reachable": float(agree[rows][problem.reachable].mean()),
        "reaches_goal": roll.reached,
        "energy": roll.energy,
        "greedy_steps": roll.steps,
        "greedy_path": [list(c) for c in roll.path],
        "episode_return": roll.episode_return,
    }
    me = problem.min_energy
    out["min_energy_optimal"] = bool(roll.reached and me is not None and abs(roll.energy - me.energy) < 1e-9)
    # the rollout's return is the environment's reward's; Q*'s is the learning reward's when set
    out["discounted_gap"] = None if problem.learning else problem.discounted.value - roll.episode_return
    out["routes"] = {}
    for which, path in (("discounted", problem.discounted.path), ("min_energy", me and me.path)):
        if path is None:
            continue
        cells = route(problem, path)
        wrong = [i for i, (s, _) in enumerate(cells) if not agree[s]]
        info: dict[str, Any] = {"agree": 1 - len(wrong) / len(cells),
                                "wrong_at_to_goal": [len(cells) - i for i in wrong]}
        if wrong:
            s, a = cells[wrong[0]]
            info["first_wrong"] = {
                "to_goal": len(cells) - wrong[0], "cell": list(problem.terrain.cell(s)),
                "gap": decision_gap(qs[s], problem.optimal[s]),  # V* - best non-optimal Q* at that cell
                "error_max": float(np.abs(q[s] - qs[s]).max()),  # the fit's worst error at that cell
                # how much the fit prefers its pick to the best optimal action
                "fit_margin": float(q[s, greedy[s]] - q[s][problem.optimal[s]].max()),
                "v_star": float(qs[s].max()),
            }
        info["errors"] = [float(np.abs(q[s] - qs[s]).max()) for s, _ in cells]
        # cells where the fit's error is below half the decision gap: its greedy action is then
        # guaranteed optimal (whatever the signs of its errors)
        gaps = [decision_gap(qs[s], problem.optimal[s]) for s, _ in cells]
        info["safe"] = sum(g is None or e < g / 2 for g, e in zip(gaps, info["errors"], strict=True))
        info["wrong"] = [not bool(agree[s]) for s, _ in cells]
        out["routes"][which] = info
    return out


# -- the run ----------------------------------------------------------------------------------------------
def summarise(problem: Problem, f: Fit, seconds: float) -> dict[str, Any]:
    """One architecture's fits: every (seed, lr) in brief, the lowest-MSE one in full."""
    scores = [score(problem, f.q[i]) for i in range(len(f.seeds))]
    best = int(np.argmin(f.mse))
    return {
        "seconds": round(seconds, 1),
        "params": sum(p.numel() for p in f.nets[0].parameters()),
        "restarts": [{"seed": s, "lr": lr, "mse": float(m), "steps": int(n), "max_abs_error": sc["max_abs_error"],
                      "agree_all": sc["agree_all"], "reaches_goal": sc["reaches_goal"],
                      "min_energy_optimal": sc["min_energy_optimal"]}
                     for s, lr, m, n, sc in zip(f.seeds, f.lrs, f.mse, f.steps, scores, strict=True)],
        # the best fit's MSE at 80 % of its run: how much it still moved at the end
        "best": {"seed": f.seeds[best], "lr": f.lrs[best], "steps": int(f.steps[best]),
                 "mse_at_80pct": float(f.curves[best, int((f.curves.shape[1] - 1) * 0.8)]), **scores[best]},
        "any_reaches_goal": sum(sc["reaches_goal"] for sc in scores),
        "any_min_energy_optimal": sum(sc["min_energy_optimal"] for sc in scores),
        "curve_best": f.curves[best].tolist(),
        "curve_every": f.curve_every,
        "_q_best": f.q[best],  # for the figures; not written to the JSON
    }


def solved(arch: dict[str, Any]) -> bool:
    """An architecture's best (lowest-MSE) fit flies a greedy path that reaches the goal at the
    minimum energy."""
    return bool(arch["best"]["reaches_goal"] and arch["best"]["min_energy_optimal"])


def run_map(problem: Problem, archs: list[str], seeds: list[int], lrs: list[float], steps: int,
            patience: int, long_steps: int = 0, smallest: bool = False) -> dict[str, Any]:
    """The oracle's numbers and gap tables for one map, every architecture's grid of fits, and
    (``long_steps``) the first architecture's best seed per lr fitted again for ``long_steps``.
    ``smallest``: ``archs`` run in the order given and stop after the first one :func:`solved`
    (the larger ones are not needed to say which is the smallest, and cost the most)."""
    model, me, disc = problem.model, problem.min_energy, problem.discounted
    start = problem.terrain.index(problem.terrain.start)
    result: dict[str, Any] = {
        "map": problem.name, "exp": problem.map or problem.name, "observation": problem.observation,
        "objective": problem.objective, "gamma": problem.gamma, "cells_fitted": len(problem.rows),
        "cells_reachable": int(problem.reachable.sum()),
        "q_star_start": problem.q_star[start].tolist(),
        "v_star_start": disc.value,
        "q_star_range": [float(problem.q_star[problem.rows].min()), float(problem.q_star[problem.rows].max())],
        "min_energy": None if me is None else {"energy": me.energy, "steps": me.steps},
        "discounted_path": None if disc.path is None else {
            "steps": len(disc.path) - 1, "energy": path_energy(model, disc.path)},
        "gaps": {"discounted": gap_table(problem, disc.path), "min_energy": gap_table(problem, me and me.path)},
        "archs": {},
    }
    for arch in archs:
        t0 = time.perf_counter()
        f = fit(problem, agent_variant(problem.agent, arch), grid(seeds, lrs), steps, patience)
        a = result["archs"][arch] = summarise(problem, f, time.perf_counter() - t0)
        b = a["best"]
        print(f"{problem.name:9s} {arch:10s} best mse {b['mse']:.3g} max err {b['max_abs_error']:.3g} "
              f"agree {b['agree_all']:.3f} reaches {b['reaches_goal']} "
              f"({a['any_reaches_goal']}/{len(a['restarts'])} fits) {a['seconds']} s", flush=True)
        if smallest and solved(a):
            break
    if long_steps:
        arch = archs[0]
        rs = result["archs"][arch]["restarts"]
        pairs = [min(((r["seed"], r["lr"]) for r in rs if r["lr"] == lr), key=lambda p: next(
            r["mse"] for r in rs if (r["seed"], r["lr"]) == p)) for lr in lrs]
        t0 = time.perf_counter()
        f = fit(problem, agent_variant(problem.agent, arch), pairs, long_steps, patience)
        a = summarise(problem, f, time.perf_counter() - t0)
        a["arch"], a["max_steps"] = arch, long_steps
        a["grid_mse"] = [next(r["mse"] for r in rs if (r["seed"], r["lr"]) == p) for p in pairs]
        a.pop("_q_best")
        result["long"] = a
        b = a["best"]
        print(f"{problem.name:9s} {arch} x {long_steps} steps: best mse {b['mse']:.3g} agree {b['agree_all']:.3f} "
              f"reaches {b['reaches_goal']} ({a['any_reaches_goal']}/{len(pairs)}) {a['seconds']} s", flush=True)
    return result


# -- report ---------------------------------------------------------------------------------------------
def _e(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f}"


def _g(v: float | None) -> str:
    return "—" if v is None else f"{v:.2e}"


def _yn(v: bool) -> str:
    return "yes" if v else "no"


def markdown(results: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    lrs = ", ".join(f"{v:g}" for v in meta["lrs"])
    lines = [
        "# Can the paper's network represent Q*? (issue 22 §1)", "",
        f"Generated by `{meta['command']}` ({meta['wall_s']:.0f} s wall, {meta['cpu_s']:.0f} s CPU"
        f"{'; cut short: the problems finished so far' if meta.get('partial') else ''}). "
        f"Each row: the lowest-MSE fit of {meta['restarts']} seeds x {len(meta['lrs'])} lrs ({lrs}), at most "
        f"{meta['steps']} full-batch Adam steps each. MSE over the 4 actions of every cell but the goal. "
        "Agreement: the fit's greedy action is one of Q*'s optimal actions (ties within 1e-9), on all cells / "
        "the cells reachable from the start / the discounted-optimal route's cells.", "",
        "| map | net | params | MSE (median of all fits) | max \\|Q−Q*\\| | agree (all / reachable / route) "
        "| greedy reaches goal | its energy | min-energy (optimum) | disc.-opt. path's energy | fits reaching goal |",
        "|---|---|---|---|---|---|---|---|---|---|---|"]
    if any(r.get("observation", "vertices") != "vertices" or r.get("objective", "paper") != "paper" for r in results):
        lines[4:4] = [*smallest_section(results, meta), "## Every problem's best fit", ""]
    for r in results:
        me = r["min_energy"]["energy"] if r["min_energy"] else None
        dp = r["discounted_path"]["energy"] if r["discounted_path"] else None
        for arch, a in r["archs"].items():
            b = a["best"]
            ra = b["routes"].get("discounted", {}).get("agree")
            lines.append(
                f"| {r['map']} | {arch} | {a['params']} | {b['mse']:.3f} "
                f"({np.median([x['mse'] for x in a['restarts']]):.3f}) | {b['max_abs_error']:.3f} | "
                f"{b['agree_all']:.3f} / {b['agree_reachable']:.3f} / {'—' if ra is None else f'{ra:.2f}'} | "
                f"{_yn(b['reaches_goal'])} | {_e(b['energy'])} | {_yn(b['min_energy_optimal'])} ({_e(me)}) | "
                f"{_e(dp)} | {a['any_reaches_goal']}/{len(a['restarts'])} |")
    longs = [r for r in results if "long" in r]
    if longs:
        lines += [
            "", f"## Longer fits: {longs[0]['long']['arch']}, best seed per lr, up to {meta['long_steps']} steps", "",
            "| map | seed, lr | MSE after the grid's steps | MSE now | steps run | max \\|Q−Q*\\| | agree (all) "
            "| reaches goal | min-energy |", "|---|---|---|---|---|---|---|---|---|"]
        for r in longs:
            for row, g in zip(r["long"]["restarts"], r["long"]["grid_mse"], strict=True):
                lines.append(
                    f"| {r['map']} | {row['seed']}, {row['lr']:g} | {g:.3e} | {row['mse']:.3e} | {row['steps']} | "
                    f"{row['max_abs_error']:.3f} | {row['agree_all']:.3f} | {_yn(row['reaches_goal'])} | "
                    f"{_yn(row['min_energy_optimal'])} |")
    lines += [
        "", "## Action gaps of Q* along the optimal routes", "",
        "Route: `disc.` the discounted-optimal greedy path of Q*, `m-e` the min-energy path. Gap: Q*(s, a) − max "
        "over the other actions of Q*(s, ·), a the route's action (0 where another action ties; negative where the "
        "route's action is not discounted-optimal). Decision gap: V*(s) − the best non-optimal action's Q*(s, ·), "
        "which ties do not zero: a fit whose errors at s are all below half of it picks an optimal action there.", "",
        "| map | route | steps | V*(start) | Q*(start: up, down, left, right) | gap at start | decision gap at start "
        "| min decision gap (steps to goal) | decision gap at 5 / 10 / 20 / 30 / 40 to goal | tied cells "
        "| actions not disc.-optimal |",
        "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        for which, label in (("discounted", "disc."), ("min_energy", "m-e")):
            g = r["gaps"][which]
            if not g:
                continue
            dg = [row for row in g if row["decision_gap"] is not None]
            mn = min(dg, key=lambda row: row["decision_gap"])
            at = {row["to_goal"]: row["decision_gap"] for row in g}
            lines.append(
                f"| {r['map']} | {label} | {len(g)} | {r['v_star_start']:.4f} | "
                f"{', '.join(f'{v:.4f}' for v in r['q_star_start'])} | {g[0]['gap']:.2e} | "
                f"{_g(g[0]['decision_gap'])} | "
                f"{mn['decision_gap']:.2e} ({mn['to_goal']}) | "
                f"{' / '.join(_g(at.get(k)) for k in (5, 10, 20, 30, 40))} | {sum(row['ties'] > 1 for row in g)} | "
                f"{sum(not row['optimal'] for row in g)} |")
    lines += [
        "", "## The best fits' errors against the gaps, along the discounted-optimal route", "",
        "Wrong: route cells where the fit's greedy action is not optimal in Q*. Safe: route cells where the fit's "
        "largest error is below half the decision gap (its greedy action is then optimal whatever the errors' signs). "
        "First wrong: the one nearest the start; there, the decision gap, the fit's largest error over the 4 "
        "actions, and its margin (how much it prefers its wrong action to the best optimal one).", "",
        "| map | net | wrong / safe / route cells | first wrong at steps to goal | decision gap there "
        "| fit error there | fit margin | V*(there) | fit's max error (all cells) |",
        "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        n = len(r["gaps"]["discounted"])
        for arch, a in r["archs"].items():
            b = a["best"]
            rt = b["routes"].get("discounted")
            if rt is None:
                continue
            fw = rt.get("first_wrong")
            head = f"| {r['map']} | {arch} | {sum(rt['wrong'])} / {rt['safe']} / {n} | "
            if fw is None:
                lines.append(head + f"— | — | — | — | — | {b['max_abs_error']:.3f} |")
            else:
                lines.append(head + f"{fw['to_goal']} | {_g(fw['gap'])} | {fw['error_max']:.2e} | "
                             f"{fw['fit_margin']:.2e} | {fw['v_star']:.4f} | {b['max_abs_error']:.3f} |")
    return "\n".join(lines) + "\n"


def smallest_section(results: list[dict[str, Any]], meta: dict[str, Any]) -> list[str]:
    """The widths and observations against the objectives: per map and objective, the smallest
    network (fewest parameters) whose best fit flies a min-energy greedy path to the goal."""
    objectives = list(dict.fromkeys(r["objective"] for r in results))
    observations = list(dict.fromkeys(r["observation"] for r in results))
    tried = ", ".join(meta["archs"])
    lines = ["## The smallest network whose best fit reaches the goal at the minimum energy", "",
             "Objectives (Hydra overrides on top of `+exp=MAP`; Q* is the exact optimum of what the agent learns, "
             "energies are always env.reward's):", ""]
    lines += [f"- `{o}`: {' '.join(f'`{v}`' for v in OBJECTIVES[o]) or 'the config (γ 0.9, env.reward)'}"
              for o in objectives]
    lines += ["", f"Archs tried in the order {tried}" + (" (`--smallest`: a map's larger archs are skipped once one "
              "is solved)" if meta.get("smallest") else "") + ". Cell: the smallest solved arch, its best fit's MSE "
              "and how many of its fits were min-energy optimal; `none` if no arch tried was. `opt. of Q*`: "
              "whether the exact Q*'s own greedy path is min-energy optimal (an upper bound on any fit).", "",
              "| map | objective | opt. of Q* | " + " | ".join(f"`{o}`" for o in observations)
              + " | smallest overall |",
              "|---|---|---|" + "---|" * len(observations) + "---|"]
    by = {(r["exp"], r["objective"], r["observation"]): r for r in results}
    for exp in dict.fromkeys(r["exp"] for r in results):
        for obj in objectives:
            cells, best = [], None
            q_opt = None
            for obs in observations:
                r = by.get((exp, obj, obs))
                if r is None:
                    cells.append("—")
                    continue
                dp, me = r["discounted_path"], r["min_energy"]
                q_opt = bool(dp and me and abs(dp["energy"] - me["energy"]) < 1e-9)
                won = [(name, a) for name, a in r["archs"].items() if solved(a)]
                if not won:
                    cells.append(f"none ({', '.join(r['archs'])})")
                    continue
                name, a = won[0]
                cells.append(f"**{name}** (MSE {a['best']['mse']:.3g}, {a['any_min_energy_optimal']}/"
                             f"{len(a['restarts'])})")
                if best is None or a["params"] < best[2]:
                    best = (name, obs, a["params"])
            overall = "none" if best is None else f"{best[0]} on `{best[1]}` ({best[2]} parameters)"
            lines.append(f"| {exp} | `{obj}` | {'—' if q_opt is None else _yn(q_opt)} | {' | '.join(cells)} "
                         f"| {overall} |")
    lines += ["", "Every fit of these variants (best = lowest MSE; `opt.`: min-energy optimal):", "",
              "| map | objective | observation | arch | params | best MSE (median) | best reaches / opt. "
              "| fits reaching / opt. | seconds |", "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        for name, a in r["archs"].items():
            b = a["best"]
            lines.append(f"| {r['exp']} | `{r['objective']}` | `{r['observation']}` | {name} | {a['params']} | "
                         f"{b['mse']:.3g} ({np.median([x['mse'] for x in a['restarts']]):.3g}) | "
                         f"{_yn(b['reaches_goal'])} / {_yn(b['min_energy_optimal'])} | {a['any_reaches_goal']} / "
                         f"{a['any_min_energy_optimal']} of {len(a['restarts'])} | {a['seconds']:.0f} |")
    return lines + [""]


def figures(results: list[dict[str, Any]], problems: dict[str, Problem], out: Path, arch: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    fig, axes = plt.subplots(1, len(results), figsize=(5.2 * len(results), 4.2), squeeze=False)
    for ax, r in zip(axes[0], results, strict=True):
        g, m = r["gaps"]["discounted"], r["gaps"]["min_energy"]
        floor = 1e-6  # a tie (gap 0) or a non-optimal route action (gap < 0) is drawn on this floor
        tg = [row["to_goal"] for row in g]
        ax.semilogy(tg, [max(row["decision_gap"] or floor, floor) for row in g], "o-", ms=3,
                    label="decision gap of Q*, discounted-optimal route")
        ax.semilogy(tg, [max(row["gap"], floor) for row in g], ".", color="tab:blue", alpha=0.4,
                    label="gap of the route's action (floor: a tie)")
        ax.semilogy([row["to_goal"] for row in m], [max(row["decision_gap"] or floor, floor) for row in m], "s--",
                    ms=2.5, alpha=0.7, color="tab:green", label="decision gap, min-energy route")
        off = [row for row in m if not row["optimal"]]
        if off:
            ax.semilogy([row["to_goal"] for row in off], [floor] * len(off), "v", color="tab:green", ms=5,
                        label="min-energy action not disc.-optimal")
        ax.semilogy(tg, [row["v_star"] for row in g], ":", color="gray", label="V*(s)")
        a = r["archs"].get(arch)
        if a is not None and "discounted" in a["best"]["routes"]:
            rt = a["best"]["routes"]["discounted"]
            ax.semilogy(tg, rt["errors"], "-", color="tab:red", lw=1, alpha=0.8,
                        label=f"best {arch} fit: max |Q−Q*| at the cell")
            bad = [(t, row) for t, row, w in zip(tg, g, rt["wrong"], strict=True) if w]
            if bad:
                ax.semilogy([t for t, _ in bad], [max(row["decision_gap"] or floor, floor) for _, row in bad], "x",
                            color="black", ms=7, label="fit's greedy action wrong")
        ax.set_xlabel("steps to goal along the route")
        ax.set_title(f"{r['map']} (V*(start) = {r['v_star_start']:.3g})")
        ax.invert_xaxis()
        ax.grid(alpha=0.3, which="both")
    axes[0][0].set_ylabel("gap / error (log)")
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(out / "action_gaps.png", dpi=120)
    plt.close(fig)
    names.append("action_gaps.png")

    fig, axes = plt.subplots(1, len(results), figsize=(5.2 * len(results), 5), squeeze=False)
    for ax, r in zip(axes[0], results, strict=True):
        p = problems[r["map"]]
        a = r["archs"].get(arch)
        ax.imshow(p.terrain.levels, cmap="terrain", alpha=0.8)
        if a is not None:
            q = np.array(a["_q_best"])
            wrong = ~p.optimal[np.arange(len(q)), q.argmax(axis=1)]
            wrong[p.terrain.index(p.terrain.goal)] = False
            ys, xs = np.divmod(np.nonzero(wrong)[0], p.terrain.width)
            ax.plot(xs, ys, "s", color="red", ms=3.2, alpha=0.6, label="fit's greedy action not optimal")
            gp = np.array(a["best"]["greedy_path"])
            ax.plot(gp[:, 0], gp[:, 1], "-", color="blue", lw=1.5, label="fit's greedy rollout")
        for path, style, label in ((p.discounted.path, "k--", "discounted-optimal"),
                                   (p.min_energy and p.min_energy.path, "m:", "min-energy")):
            if path:
                c = np.array(path)
                ax.plot(c[:, 0], c[:, 1], style, lw=1.2, label=label)
        ax.plot(*p.terrain.start, "o", color="lime", ms=7)
        ax.plot(*p.terrain.goal, "*", color="gold", ms=11)
        ax.set_title(f"{r['map']}: best {arch} fit")
    axes[0][0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(out / "greedy_errors.png", dpi=120)
    plt.close(fig)
    names.append("greedy_errors.png")

    fig, ax = plt.subplots(figsize=(7, 4.5))
    colours = dict(zip([r["map"] for r in results], ["tab:blue", "tab:orange", "tab:green", "tab:purple"],
                       strict=False))
    styles = dict(zip(results[0]["archs"], ["-", "--", "-.", ":"], strict=False))
    for r in results:
        for name, a in r["archs"].items():
            c = np.array(a["curve_best"])
            ax.semilogy(np.arange(len(c)) * a["curve_every"], c, styles.get(name, "-"), color=colours.get(r["map"]),
                        label=f"{r['map']} {name}")
        if "long" in r:
            c = np.array(r["long"]["curve_best"])
            ax.semilogy(np.arange(len(c)) * r["long"]["curve_every"], c, "-", lw=0.6, alpha=0.6,
                        color=colours.get(r["map"]), label=f"{r['map']} {r['long']['arch']}, long fit")
    ax.set_xlabel("Adam step")
    ax.set_ylabel("full-batch MSE (best restart)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "fit_curves.png", dpi=120)
    plt.close(fig)
    names.append("fit_curves.png")
    return names


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", nargs="+", default=list(MAPS))
    ap.add_argument("--archs", nargs="+", default=list(ARCHS), help="LxW hidden layers, -plain: no dueling head")
    ap.add_argument("--restarts", type=int, default=10, help="seeds 0..N-1")
    ap.add_argument("--lrs", nargs="+", type=float, default=list(LRS))
    ap.add_argument("--steps", type=int, default=8000, help="Adam steps at most")
    ap.add_argument("--patience", type=int, default=1000, help="steps without a 0.1 %% gain before lr / 10")
    ap.add_argument("--long-steps", type=int, default=50000,
                    help="refit the first arch's best seed per lr for this many steps (0: no)")
    ap.add_argument("--observations", nargs="+", default=None,
                    help="env.observation values to fit on (position-only: vertices rectangle relative); "
                         "default: the config's")
    ap.add_argument("--objectives", nargs="+", default=["paper"], choices=sorted(OBJECTIVES),
                    help="what Q* is the optimum of (OBJECTIVES: γ and agent.learning_reward)")
    ap.add_argument("--smallest", action="store_true",
                    help="per map, stop at the first arch (in --archs order) whose best fit is min-energy optimal")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures (one panel per problem)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--json", default="representability.json", help="file name under --out")
    ap.add_argument("--md", type=Path, default=HERE / "representability.md")
    ap.add_argument("--command", default=None, help="the command line to print in the report")
    ap.add_argument("--merge", nargs="+", type=Path, default=None,
                    help="no fitting: write --md from these JSON files of runs made side by side")
    args = ap.parse_args(argv)
    if args.merge:
        merge(args.merge, args.md)
        return
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    t0, c0 = time.perf_counter(), time.process_time()
    seeds = list(range(args.restarts))
    command = args.command or " ".join(["python experiments/mechanism/representability.py",
                                        *(sys.argv[1:] if argv is None else argv)])
    meta = {"command": command, "restarts": args.restarts, "lrs": args.lrs,
            "steps": args.steps, "patience": args.patience, "long_steps": args.long_steps, "archs": args.archs,
            "torch": torch.__version__, "observations": args.observations, "objectives": args.objectives,
            "smallest": args.smallest}
    results, problems = [], {}
    for name in args.maps:
        for obs in args.observations or [None]:
            for objective in args.objectives:
                p = load_problem(name, obs, objective)
                problems[p.name] = p
                results.append(run_map(p, args.archs, seeds, args.lrs, args.steps, args.patience, args.long_steps,
                                       args.smallest))
                # after every problem, so that a run cut short (a busy machine) still leaves its tables
                meta.update(wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0, partial=True)
                write(results, meta, args.out / args.json, args.md)
    meta.update(wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0, partial=False)
    names = [] if args.no_figures else figures(results, problems, args.out, args.archs[0])
    write(results, meta, args.out / args.json, args.md)
    print(f"wrote {args.out / args.json}, {args.md}, {', '.join(names)}: "
          f"{meta['wall_s']:.0f} s wall, {meta['cpu_s']:.0f} s CPU")


def write(results: list[dict[str, Any]], meta: dict[str, Any], json_path: Path, md: Path) -> None:
    """The JSON (without the figures' Q tables) and the markdown report."""
    plain = [{**r, "archs": {k: {f: v for f, v in a.items() if f != "_q_best"} for k, a in r["archs"].items()}}
             for r in results]
    json_path.write_text(json.dumps({"meta": meta, "maps": plain}, indent=1))
    md.write_text(markdown(plain, meta))


def merge(paths: list[Path], md: Path) -> None:
    """One report from runs made side by side (e.g. one process per map): their problems in the
    order given; wall time the longest run's, CPU time the sum, the commands all listed."""
    runs = [json.loads(p.read_text()) for p in paths]
    meta = {**runs[0]["meta"], "command": "`; `".join(r["meta"]["command"] for r in runs),
            "wall_s": max(r["meta"]["wall_s"] for r in runs), "cpu_s": sum(r["meta"]["cpu_s"] for r in runs),
            "partial": any(r["meta"].get("partial") for r in runs)}
    md.write_text(markdown([m for r in runs for m in r["maps"]], meta))


if __name__ == "__main__":
    main()
