"""A planner network for maps it has never seen: a value-iteration network (VIN-style) on the
``map`` observation, and a fully convolutional Q map as the alternative it is measured against.

:class:`VINPlanner` (the one that is pre-trained and committed):

1. **Learned edge model.** For each cell and each of the 4 actions, the level difference to the
   neighbour (clipped to ±3, one-hot: levels are integers) or "the neighbour is off the map" goes
   through a small per-edge MLP (1x1 convolutions, shared by all cells and actions: translation
   invariant, so it runs on any map size) that outputs logits over the five move kinds: walk, roll,
   hop, hazard, blocked. This is
   VIN's learned reward/transition module; here the move's cost depends on the level *change*, so
   the module reads edges, not cells.
2. **Value-iteration module.** The kinds and the reward settings (``env.reward.*``, an input, not
   learned: the same weights plan for any rewards) give every edge a reward; Bellman backups with
   γ = 1, ``V(s) = max_a [r(s, a) + V(s')]`` (the goal worth its reward, a hazard terminal), are
   iterated *until they stop changing* instead of a fixed K (as in DT-VIN's adaptive depth, and
   Bellman-Ford's bound: at most one iteration per step of the longest optimal path), so a 40 x 40
   map or a long detour is planned as exactly as a 16 x 16 one. A second pass counts the steps
   along optimal moves, and ties in energy go to the fewest steps, the mission's rule.
3. **Acting.** ``forward(observation)`` returns the rover's 4 action values (QValueActor-ready):
   the goal reward minus the energy still to spend, less ``1e-9`` per step to go (the tie rule,
   far below any energy difference), the hazard reward for a hazard.

At inference the kinds are hardened (argmax) so the values are exact sums of the configured
rewards; training uses the soft kinds (softmax) in a one-step Bellman backup against the oracle's
values (see ``hopper_rl.pretrain``). Values are computed in float64: with ties broken by 1e-9 per
step, float32's 1e-6 resolution at magnitude 10 would not do.

:class:`ConvQMap` (the alternative): the same edge features and target channel through a stack of
dilated 3x3 convolutions (receptive field wider than a 40 x 40 map) straight to 4 Q maps; it has to
learn planning itself from the same oracle targets.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn

from hopper_rl.env.rules import ACTION_DELTAS, NUM_ACTIONS, Rewards
from hopper_rl.errors import HopperError
from hopper_rl.safe_load import load_data_only

FORMAT = "hopper_rl.planner/1"
KINDS = ("walk", "roll", "hop", "hazard", "blocked")
WALK, ROLL, HOP, HAZARD, BLOCKED = range(5)
DIFF_CLIP = 3.0
TIE_EPS = 1e-9  # per step to go: ties in energy go to the fewest steps
INF = float("inf")


def shift(x: torch.Tensor, dx: int, dy: int, fill: float) -> torch.Tensor:
    """``y[..., i, j] = x[..., i + dy, j + dx]`` (the neighbour's value), ``fill`` beyond the grid."""
    padded = F.pad(x, (1, 1, 1, 1), value=fill)
    h, w = x.shape[-2:]
    return padded[..., 1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]


def edge_features(obs: torch.Tensor) -> torch.Tensor:
    """``(B, 4, 2, H', W')`` per action: clipped level difference to the neighbour, neighbour off map.

    ``obs`` is the ``map`` observation ``(B, 4, H', W')`` (channels level, off_map, rover, target).
    """
    level, off = obs[:, 0], obs[:, 1]
    feats = []
    for dx, dy in ACTION_DELTAS:
        n_off = shift(off, dx, dy, 1.0)
        d = (shift(level, dx, dy, 0.0) - level).clamp(-DIFF_CLIP, DIFF_CLIP) * (1 - n_off)
        feats.append(torch.stack([d / DIFF_CLIP, n_off], dim=1))
    return torch.stack(feats, dim=1)


EDGE_CODES = 2 * int(DIFF_CLIP) + 2  # level differences -3..3 (clipped), then "neighbour off the map"


def edge_codes(obs: torch.Tensor) -> torch.Tensor:
    """``(B, 4, H', W')`` int64 per action: the clipped level difference as a category (0..6 for
    -3..3), or 7 when the neighbour is off the map. Levels are integers, so a difference is a
    category; one-hot codes let each be learned without interfering with the others."""
    f = edge_features(obs)
    d = torch.round(f[:, :, 0] * DIFF_CLIP).to(torch.int64) + int(DIFF_CLIP)
    return torch.where(f[:, :, 1] > 0.5, EDGE_CODES - 1, d)


@dataclass(frozen=True)
class Plan:
    """What the VIN computes on one batch of maps (all ``(B, H', W')`` or ``(B, 4, H', W')``)."""

    q: torch.Tensor  # action values in reward units, with the tie rule applied
    energy: torch.Tensor  # min energy to go, inf where the goal cannot be reached
    steps: torch.Tensor  # steps to go along optimal moves
    kinds: torch.Tensor  # (B, 4, H', W') move kind per edge (argmax)
    iterations: int

    @property
    def value(self) -> torch.Tensor:
        """V(s) = max_a Q(s, a): the value map the Rerun recording shows."""
        return self.q.max(dim=1).values


def reward_vector(rewards: Rewards, off_map: str) -> dict[str, float]:
    blocked = rewards.hazard if off_map == "hazard" else rewards.walk
    return {"walk": rewards.walk, "roll": rewards.roll, "hop": rewards.hop, "hazard": rewards.hazard,
            "blocked": blocked, "goal": rewards.goal, "off_map_hazard": float(off_map == "hazard")}


class VINPlanner(nn.Module):
    """Edge model + value iteration to convergence (see the module docstring)."""

    arch = "vin"

    def __init__(self, hidden: int = 32, rewards: Rewards | None = None, off_map: str = "blocked",
                 max_iterations: int | None = None) -> None:
        super().__init__()
        self.hidden = int(hidden)
        self.edge = nn.Sequential(
            nn.Conv2d(EDGE_CODES, hidden, 1), nn.Tanh(), nn.Conv2d(hidden, hidden, 1), nn.Tanh(),
            nn.Conv2d(hidden, len(KINDS), 1),
        )
        self.max_iterations = max_iterations
        self.set_rewards(rewards or Rewards(), off_map)

    def set_rewards(self, rewards: Rewards, off_map: str = "blocked") -> None:
        """The rewards and off-map rule to plan for (inputs, not weights)."""
        self.rewards, self.off_map = rewards, off_map

    def kind_logits(self, obs: torch.Tensor) -> torch.Tensor:
        """``(B, 4 actions, 5 kinds, H', W')``."""
        codes = edge_codes(obs)  # (B, 4, H', W')
        b, a, h, w = codes.shape
        onehot = F.one_hot(codes, EDGE_CODES).to(torch.float32).permute(0, 1, 4, 2, 3)
        return self.edge(onehot.reshape(b * a, EDGE_CODES, h, w)).reshape(b, a, len(KINDS), h, w)

    @staticmethod
    def candidates(landing: torch.Tensor, here: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        """``(B, 4 actions, 5 kinds, H', W')``: what a Bellman backup gives each edge under each kind.

        ``landing`` (B, H', W') is the value of arriving in a cell (the goal reward at the goal),
        ``here`` the value of staying, ``rewards`` (B, 5) the per-map rewards of the five kinds:
        walk/roll/hop land on the neighbour, a hazard ends the episode, a blocked move stays.
        """
        r = rewards[:, :, None, None]
        out = []
        for dx, dy in ACTION_DELTAS:
            nxt = shift(landing, dx, dy, 0.0)
            out.append(torch.stack([r[:, WALK] + nxt, r[:, ROLL] + nxt, r[:, HOP] + nxt,
                                    r[:, HAZARD].expand_as(nxt), r[:, BLOCKED] + here], dim=1))
        return torch.stack(out, dim=1)

    def backup_nll(self, obs: torch.Tensor, landing: torch.Tensor, here: torch.Tensor, rewards: torch.Tensor,
                   target: torch.Tensor, mask: torch.Tensor, scale: torch.Tensor, tau: float = 0.05) -> torch.Tensor:
        """Training loss: how well the edge model's kinds explain the oracle's backups ``target``.

        Each kind predicts a backup value (:meth:`candidates`); the loss is the negative log
        likelihood of the target under the mixture ``sum_k p_k N(candidate_k, (tau * scale)^2)``.
        A plain squared error of the soft backup ``sum_k p_k candidate_k`` was tried first: its
        gradient telling a walk from a roll (a difference of one move cost) drowns in the hazard
        term's (15 reward units), and it stalled with rolls and hops read as walks.
        """
        logp = self.kind_logits(obs).log_softmax(dim=2)
        z = (self.candidates(landing, here, rewards) - target[:, :, None]) / (tau * scale[:, None, None, None, None])
        nll = -torch.logsumexp(logp - 0.5 * z**2, dim=2)
        return nll[mask].mean()

    @torch.no_grad()
    def plan(self, obs: torch.Tensor) -> Plan:
        """Hard kinds, value iteration until nothing changes, then steps and the tie rule."""
        obs = obs.to(torch.float32)
        kinds = self.kind_logits(obs).argmax(dim=2)  # (B, 4, H', W')
        rw = reward_vector(self.rewards, self.off_map)
        cost = torch.zeros(kinds.shape, dtype=torch.float64)
        for k, name in ((WALK, "walk"), (ROLL, "roll"), (HOP, "hop")):
            cost = torch.where(kinds == k, -rw[name], cost)
        moving = (kinds == WALK) | (kinds == ROLL) | (kinds == HOP)
        on_map = obs[:, 1] < 0.5
        goal = (obs[:, 3] > 0.5) & on_map
        energy = torch.where(goal, 0.0, INF).to(torch.float64)
        limit = self.max_iterations or int(on_map[0].numel()) + 1
        it = 0
        for it in range(1, limit + 1):  # noqa: B007 (reported)
            cand = torch.stack([shift(energy, dx, dy, INF) for dx, dy in ACTION_DELTAS], dim=1)
            cand = torch.where(moving, cost + cand, INF).min(dim=1).values
            new = torch.where(goal | ~on_map, energy, torch.minimum(energy, cand))
            # exact sums of a few decimal costs; differences under 1e-12 are rounding, not progress
            if torch.all((new == energy) | ((new - energy).abs() <= 1e-12)):
                energy = new
                break
            energy = new
        # steps to go, along moves that keep the energy optimal (the tie rule)
        reach = torch.isfinite(energy)
        nxt_e = torch.stack([shift(energy, dx, dy, INF) for dx, dy in ACTION_DELTAS], dim=1)
        optimal = moving & reach[:, None] & (cost + nxt_e <= energy[:, None] + 1e-9)
        steps = torch.where(goal, 0.0, INF).to(torch.float64)
        for _ in range(limit):
            cand = torch.stack([shift(steps, dx, dy, INF) for dx, dy in ACTION_DELTAS], dim=1)
            cand = torch.where(optimal, 1 + cand, INF).min(dim=1).values
            new = torch.where(goal | ~on_map, steps, torch.minimum(steps, cand))
            if torch.equal(new, steps):
                break
            steps = new
        nxt_steps = torch.stack([shift(steps, dx, dy, INF) for dx, dy in ACTION_DELTAS], dim=1)
        landing = rw["goal"] - nxt_e - TIE_EPS * torch.where(torch.isfinite(nxt_steps), nxt_steps, 0.0)
        q = torch.where(moving & torch.isfinite(nxt_e), -cost + landing, rw["hazard"] - 1.0)
        stay = rw["blocked"] + rw["goal"] - energy - TIE_EPS * (steps + 1)
        if rw["off_map_hazard"]:
            stay = torch.full_like(energy, rw["hazard"])
        q = torch.where(kinds == BLOCKED, torch.where(reach, stay, rw["hazard"] - 1.0)[:, None].expand_as(q), q)
        q = torch.where(kinds == HAZARD, rw["hazard"], q)
        return Plan(q, energy, steps, kinds, it)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """``(..., 4, H', W')`` map observations -> ``(..., 4)`` float64 action values at the rover's cell."""
        batch = observation.shape[:-3]
        obs = observation.reshape(-1, *observation.shape[-3:])
        q = self.plan(obs).q  # (B, 4, H', W')
        rover = obs[:, 2].reshape(obs.shape[0], -1).argmax(dim=1)
        values = q.reshape(q.shape[0], NUM_ACTIONS, -1)[torch.arange(obs.shape[0]), :, rover]
        # float64: the tie rule (1e-9 per step) is below float32's resolution at magnitude 10
        return values.reshape(*batch, NUM_ACTIONS)

    def q_table(self, observation: torch.Tensor) -> torch.Tensor:
        """``(H * W, 4)`` action values of every on-map cell, from one ``(4, H+2, W+2)`` observation
        (the values do not depend on where the rover stands; only its channel does)."""
        q = self.plan(observation[None]).q[0][:, 1:-1, 1:-1]
        return q.reshape(NUM_ACTIONS, -1).T.contiguous()

    def config(self) -> dict[str, Any]:
        return {"arch": self.arch, "hidden": self.hidden}


class ConvQMap(nn.Module):
    """The alternative: dilated 3x3 convolutions from edge features + target to 4 Q maps."""

    arch = "conv"

    def __init__(self, hidden: int = 48, dilations: tuple[int, ...] = (1, 2, 4, 8, 16, 1, 2, 4, 8, 16, 1)) -> None:
        super().__init__()
        self.hidden, self.dilations = int(hidden), tuple(int(d) for d in dilations)
        layers: list[nn.Module] = [nn.Conv2d(4 * 2 + 2, hidden, 3, padding=1), nn.ReLU()]
        for d in self.dilations:
            layers += [nn.Conv2d(hidden, hidden, 3, padding=d, dilation=d), nn.ReLU()]
        layers.append(nn.Conv2d(hidden, NUM_ACTIONS, 1))
        self.net = nn.Sequential(*layers)
        self.rewards, self.off_map = Rewards(), "blocked"

    def set_rewards(self, rewards: Rewards, off_map: str = "blocked") -> None:
        self.rewards, self.off_map = rewards, off_map

    def q_maps(self, obs: torch.Tensor) -> torch.Tensor:
        f = edge_features(obs)
        x = torch.cat([f.flatten(1, 2), obs[:, 1:2], obs[:, 3:4]], dim=1)
        return self.net(x)

    def plan(self, obs: torch.Tensor) -> Plan:
        with torch.no_grad():
            q = self.q_maps(obs.to(torch.float32)).to(torch.float64)
        nan = torch.full(q.shape[:1] + q.shape[2:], float("nan"), dtype=torch.float64)
        return Plan(q, nan, nan, torch.zeros(q.shape, dtype=torch.int64), 0)

    forward = VINPlanner.forward
    q_table = VINPlanner.q_table

    def config(self) -> dict[str, Any]:
        return {"arch": self.arch, "hidden": self.hidden, "dilations": list(self.dilations)}


ARCHITECTURES = {"vin": VINPlanner, "conv": ConvQMap}


def make_planner(agent: Mapping[str, Any] | Any) -> nn.Module:
    """``pretrain.yaml: planner`` -> a planner network (``arch``: vin | conv)."""
    arch = str(agent.get("arch", "vin"))
    if arch not in ARCHITECTURES:
        raise HopperError(f"planner.arch must be one of {sorted(ARCHITECTURES)}, got {arch!r}")
    kwargs: dict[str, Any] = {"hidden": int(agent.get("hidden", 32 if arch == "vin" else 48))}
    if arch == "conv" and agent.get("dilations") is not None:
        kwargs["dilations"] = tuple(int(d) for d in agent["dilations"])
    return ARCHITECTURES[arch](**kwargs)


def planner_state(planner: nn.Module, **extra: Any) -> dict[str, Any]:
    return {"format": FORMAT, "architecture": planner.config(), "weights": planner.state_dict(), **extra}


def is_planner_file(path: str | Path) -> bool:
    """Whether ``path`` is a planner checkpoint (and not, say, a run's ``checkpoint.pt``)."""
    try:
        ckpt = torch.load(Path(path), map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001 (anything unreadable is simply not a planner file)
        return False
    return isinstance(ckpt, dict) and ckpt.get("format") == FORMAT


def load_planner(path: str | Path) -> tuple[nn.Module, dict[str, Any]]:
    """Load a planner checkpoint; anything that is not a sound one is a one-line :class:`HopperError`."""
    path = Path(path)
    if not path.is_file():
        raise HopperError(f"checkpoint not found: {path}")
    ckpt = load_data_only(path)  # a planner file is tensors, numbers and strings; nothing else is executed
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise HopperError(f"{path}: not a hopper_rl planner checkpoint (expected format {FORMAT})")
    arch = ckpt.get("architecture")
    if not isinstance(arch, dict) or not isinstance(ckpt.get("weights"), Mapping):
        raise HopperError(f"{path}: planner checkpoint lacks its architecture or weights")
    try:
        planner = make_planner(arch)
        planner.load_state_dict(ckpt["weights"])
    except HopperError as exc:
        raise HopperError(f"{path}: {exc}") from None
    except (RuntimeError, KeyError, TypeError, ValueError) as exc:
        first = str(exc).split("\n")[0]
        raise HopperError(f"{path}: planner weights do not match its architecture: {first}") from None
    if not all(torch.isfinite(p).all() for p in planner.state_dict().values()):
        raise HopperError(f"{path}: planner holds NaN or infinite weights")
    planner.eval()
    return planner, ckpt
