"""One hopping rover as a Gymnasium environment, for peer libraries (Stable-Baselines3 and the like).

It is built from the very tables hopper_rl's batched TorchRL ``HopperEnv`` indexes
(:func:`~hopper_rl.env.rules.transition_table`, :func:`~hopper_rl.env.observations.observation_table`),
so a peer learns exactly the MDP our agents learn: same moves, rewards, off-map rule, observation
and step cap. ``terminated`` is the goal or a hazard; ``truncated`` is the step cap only (so a
peer's replay can bootstrap through time-outs, as SB3 does by default).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hopper_rl.env.observations import observation_table
from hopper_rl.env.rules import NUM_ACTIONS, Rewards, TransitionTable, check_off_map, transition_table
from hopper_rl.errors import HopperError
from hopper_rl.terrain import Terrain

START_MODES = ("fixed", "random")


class HopperGymEnv(gym.Env[np.ndarray, np.int64]):
    """A single rover on ``terrain``; actions 0..3 = up, down, left, right (``rules.ACTION_NAMES``).

    ``reset(options={"state": s})`` (flat index ``y * W + x``) or ``options={"cell": (x, y)}``
    places the rover anywhere, which tests use to hold every transition against the table.
    ``info`` carries ``cell`` ([x, y]), ``state`` (flat index) and, after a step, ``reached_goal``.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        terrain: Terrain,
        rewards: Rewards = Rewards(),
        off_map: str = "blocked",
        max_steps: int = 1000,
        observation: str = "vertices",
        patch_radius: int = 2,
        start_mode: str = "fixed",
    ) -> None:
        if max_steps < 1:
            raise HopperError(f"env.max_steps must be >= 1, got {max_steps}")
        if start_mode not in START_MODES:
            raise HopperError(f"env.start_mode must be one of {START_MODES}, got {start_mode!r}")
        self.terrain = terrain
        self.rewards = rewards
        self.off_map = check_off_map(off_map)
        self.max_steps = int(max_steps)
        self.start_mode = start_mode
        self.observation_kind = observation
        self.table: TransitionTable = transition_table(terrain.levels, terrain.goal, rewards, off_map)
        self.obs_table = observation_table(terrain, observation, patch_radius)
        # Bounds from the table itself (every observation is one of its rows, so check_env's
        # "observation in space" holds by construction); one scalar range rather than per-column
        # ranges, since some columns are constant (patch's own-cell difference) and a Box with
        # low == high draws a checker warning. For 'vertices' this is exactly [-1, 1].
        self.observation_space = spaces.Box(
            low=float(self.obs_table.min()), high=float(self.obs_table.max()),
            shape=self.obs_table.shape[1:], dtype=np.float32,
        )
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.n_states = terrain.levels.size
        self.start_state = terrain.index(terrain.start)
        goal = terrain.index(terrain.goal)
        self._start_pool = np.array([s for s in range(self.n_states) if s != goal], dtype=np.int64)
        self.state = self.start_state
        self.steps = 0

    def _obs(self) -> np.ndarray:
        # A copy: callers (replay buffers) may keep it, and the table must stay intact.
        return self.obs_table[self.state].copy()

    def _info(self) -> dict[str, Any]:
        return {"state": int(self.state), "cell": list(self.terrain.cell(self.state))}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        if "state" in options:
            state = int(options["state"])
            if not 0 <= state < self.n_states:
                raise HopperError(f"state {state} is off the map (0..{self.n_states - 1})")
        elif "cell" in options:
            x, y = (int(v) for v in options["cell"])
            if not (0 <= x < self.terrain.width and 0 <= y < self.terrain.height):
                w, h = self.terrain.width, self.terrain.height
                raise HopperError(f"cell [{x}, {y}] is off the {w} x {h} map")
            state = self.terrain.index((x, y))
        elif self.start_mode == "random":
            state = int(self._start_pool[self.np_random.integers(len(self._start_pool))])
        else:
            state = self.start_state
        self.state = state
        self.steps = 0
        return self._obs(), self._info()

    def step(self, action: int | np.integer) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = int(action)
        if not 0 <= a < NUM_ACTIONS:
            raise HopperError(f"action must be in 0..{NUM_ACTIONS - 1}, got {action!r}")
        s = self.state
        self.state = int(self.table.next_state[s, a])
        self.steps += 1
        terminated = bool(self.table.terminal[s, a])
        # Same rule as HopperEnv: the cap truncates only an episode that did not end by itself.
        truncated = self.steps >= self.max_steps and not terminated
        info = self._info()
        info["reached_goal"] = bool(self.table.reached_goal[s, a])
        return self._obs(), float(self.table.reward[s, a]), terminated, truncated, info
