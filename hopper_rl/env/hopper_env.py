"""The rover MDP as a batched TorchRL environment.

``HopperEnv(terrain, num_envs=N)`` steps N rovers at once as tensors (``batch_size=[N]``): the
whole MDP is precomputed into a transition table (:func:`~hopper_rl.env.rules.transition_table`)
and an observation table, so a step is a handful of gathers with no Python loop over rovers.
TorchRL's own ``ParallelEnv``/``SerialEnv`` would run N copies of a one-rover env, costing a
Python ``step`` per rover per frame; a 30 x 30 grid MDP is far cheaper than that overhead.

Keys: ``observation`` (float, the encoding chosen by ``observation``), ``cell`` (int64 ``[x, y]``),
``action`` (categorical 0..3, see ``rules.ACTION_NAMES``), ``reward``, ``done``, ``terminated``
(goal or hazard) and ``truncated`` (the step cap ``max_steps`` was hit). Finished rovers are reset
through TorchRL's partial ``_reset`` mask; untouched rovers keep their state.

Stochastic transitions (Eq. 3), ``slip`` (default 0): at every step each rover's move, with
probability ``slip``, lands as if one of the three *other* actions had been taken, chosen uniformly
(each with probability ``slip / 3``); the move's kind, reward and termination are then those of the
executed action, from the same table. The agent still sees and learns from the action it chose.
The draws come from the environment's own seeded generator (``rng``: one uniform and one integer
per rover per step). With ``slip == 0`` nothing is drawn and the step is exactly the deterministic
one, so every result obtained before the option existed is unchanged. :meth:`transition` stays
deterministic (the greedy path and the oracle checks read it);
:mod:`hopper_rl.oracle.stochastic` solves the stochastic MDP exactly.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from hopper_rl.env.observations import observation_table
from hopper_rl.env.rules import Rewards, TransitionTable, check_off_map, transition_table
from hopper_rl.errors import HopperError
from hopper_rl.terrain import Terrain

START_MODES = ("fixed", "random")


class HopperEnv(EnvBase):
    """N hopping rovers on one level map."""

    def __init__(
        self,
        terrain: Terrain,
        num_envs: int = 1,
        rewards: Rewards | None = None,
        off_map: str = "blocked",
        max_steps: int = 1000,
        observation: str = "vertices",
        patch_radius: int = 2,
        start_mode: str = "fixed",
        seed: int | None = None,
        device: str | torch.device = "cpu",
        slip: float = 0.0,
    ) -> None:
        if num_envs < 1:
            raise HopperError(f"env.num_envs must be >= 1, got {num_envs}")
        if max_steps < 1:
            raise HopperError(f"env.max_steps must be >= 1, got {max_steps}")
        if start_mode not in START_MODES:
            raise HopperError(f"env.start_mode must be one of {START_MODES}, got {start_mode!r}")
        if not 0.0 <= float(slip) < 1.0:
            raise HopperError(f"env.slip must be in [0, 1), got {slip}")
        super().__init__(batch_size=torch.Size([num_envs]), device=device)
        self.slip = float(slip)
        self.terrain = terrain
        self.rewards = rewards or Rewards()
        self.off_map = check_off_map(off_map)
        self.max_steps = int(max_steps)
        self.start_mode = start_mode
        self.observation_kind = observation
        self.table: TransitionTable = transition_table(
            terrain.levels, terrain.goal, self.rewards, off_map, cost_scale=terrain.cost_scale
        )  # cost_scale: terrain=body's optional gravity-scaled costs (None: the paper's)
        dev = self.device
        self._next = torch.as_tensor(self.table.next_state, device=dev)
        self._reward = torch.as_tensor(self.table.reward, dtype=torch.float32, device=dev)
        self._terminal = torch.as_tensor(self.table.terminal, device=dev)
        self._goal_hit = torch.as_tensor(self.table.reached_goal, device=dev)
        obs = observation_table(terrain, observation, patch_radius)
        self._obs = torch.as_tensor(obs, device=dev)
        w = terrain.width
        cells = np.stack(np.divmod(np.arange(terrain.levels.size), w)[::-1], axis=1)
        self._cells = torch.as_tensor(cells, dtype=torch.int64, device=dev)
        self._start = terrain.index(terrain.start)
        # Random starts draw from every cell but the goal.
        self._start_pool = torch.tensor(
            [s for s in range(terrain.levels.size) if s != terrain.index(terrain.goal)], device=dev
        )
        self.state = torch.full((num_envs,), self._start, dtype=torch.int64, device=dev)
        self.steps = torch.zeros(num_envs, dtype=torch.int64, device=dev)
        self.rng = torch.Generator(device=dev)
        self.rng.manual_seed(0 if seed is None else int(seed))
        self._make_specs(num_envs, tuple(obs.shape[1:]))  # (D,), or (C, H, W) for a map

    def _make_specs(self, n: int, obs_shape: tuple[int, ...]) -> None:
        h, w = self.terrain.height, self.terrain.width
        shape = torch.Size([n])
        self.observation_spec = Composite(
            observation=Unbounded((n, *obs_shape), dtype=torch.float32, device=self.device),
            cell=Bounded(
                low=torch.zeros(n, 2, dtype=torch.int64),
                high=torch.tensor([w - 1, h - 1]).expand(n, 2).clone(),
                shape=(n, 2),
                dtype=torch.int64,
                device=self.device,
            ),
            shape=shape,
            device=self.device,
        )
        self.action_spec = Categorical(4, shape=shape, dtype=torch.int64, device=self.device)
        self.reward_spec = Unbounded((n, 1), dtype=torch.float32, device=self.device)
        flag = Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(),
            shape=shape, device=self.device,
        )

    # -- TorchRL hooks ---------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(0 if seed is None else int(seed))

    def _draw_starts(self, count: int) -> torch.Tensor:
        if self.start_mode == "fixed":
            return torch.full((count,), self._start, dtype=torch.int64, device=self.device)
        pick = torch.randint(len(self._start_pool), (count,), generator=self.rng, device=self.device)
        return self._start_pool[pick]

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        restore = kwargs.get("restore")  # {"state", "steps"}: a resumed run puts its rovers back
        if restore is not None:
            self.state = restore["state"].clone()
            self.steps.copy_(restore["steps"])
        elif mask is None:
            self.state = self._draw_starts(self.batch_size[0])
            self.steps.zero_()
        else:
            mask = mask.reshape(-1)
            self.state[mask] = self._draw_starts(int(mask.sum()))
            self.steps[mask] = 0
        false = torch.zeros(self.batch_size[0], 1, dtype=torch.bool, device=self.device)
        return TensorDict(
            {
                "observation": self._obs[self.state],
                "cell": self._cells[self.state],
                "done": false,
                "terminated": false.clone(),
                "truncated": false.clone(),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").reshape(-1).long()
        if self.slip > 0.0:
            action = self.slipped(action)
        state, reward, terminated = self.transition(self.state, action)
        self.state = state
        self.steps += 1
        truncated = (self.steps >= self.max_steps) & ~terminated
        return TensorDict(
            {
                "observation": self._obs[state],
                "cell": self._cells[state],
                "reward": reward.unsqueeze(-1),
                "done": (terminated | truncated).unsqueeze(-1),
                "terminated": terminated.unsqueeze(-1),
                "truncated": truncated.unsqueeze(-1),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def slipped(self, action: torch.Tensor) -> torch.Tensor:
        """The actions executed for the chosen ``action`` under ``slip`` (Eq. 3; see the module
        docstring): each one, with probability ``slip``, replaced by one of the other three."""
        n = action.shape[0]
        slips = torch.rand(n, generator=self.rng, device=self.device) < self.slip
        shift = torch.randint(1, 4, (n,), generator=self.rng, device=self.device)  # 1..3: another action
        return torch.where(slips, (action + shift) % 4, action)

    # -- raw tensor access (the oracle checks, benchmarks, greedy rollouts) -------------------
    def transition(
        self, state: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(next_state, reward, terminated)`` for flat states and actions, no side effects."""
        return self._next[state, action], self._reward[state, action], self._terminal[state, action]

    def reached_goal(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self._goal_hit[state, action]

    @property
    def observations(self) -> torch.Tensor:
        """The ``(H * W, D)`` observation table."""
        return self._obs

    @property
    def cells(self) -> torch.Tensor:
        """The ``(H * W, 2)`` table of ``[x, y]`` per flat state."""
        return self._cells
