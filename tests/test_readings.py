"""The readings the paper leaves open, as options (issue 11 §2): observations and network forms.
Exact values on hand-made maps and hand-set networks."""


import numpy as np
import pytest
import torch
from torchrl.envs import check_env_specs

from hopper_rl.env import HopperEnv
from hopper_rl.env.observations import OBSERVATIONS, observation_table
from hopper_rl.terrain import Terrain

# 5 columns x 4 rows, goal at [4, 1]
T = Terrain(np.zeros((4, 5), dtype=np.int64), (0, 0), (4, 1))


def test_rectangle_observation_is_two_corners_scaled_like_vertices():
    table = observation_table(T, "rectangle")
    assert table.shape == (20, 4)
    s = T.index((2, 1))
    # corners (2, 1) and (3, 2), x by W = 5 and y by H = 4 to [-1, 1]
    assert table[s].tolist() == pytest.approx([2 * 2 / 5 - 1, 2 * 1 / 4 - 1, 2 * 3 / 5 - 1, 2 * 2 / 4 - 1])
    assert table[T.index((0, 0))].tolist() == pytest.approx([-1.0, -1.0, -1 + 2 / 5, -0.5])
    assert table[T.index((4, 3))].tolist() == pytest.approx([1 - 2 / 5, 0.5, 1.0, 1.0])
    # the rectangle's corners are vertices' first and last corner
    vertices = observation_table(T, "vertices")
    assert np.array_equal(table, vertices[:, [0, 1, 6, 7]])


def test_relative_observation_is_offset_to_target_over_canvas():
    table = observation_table(T, "relative")
    assert table.shape == (20, 2)
    assert table[T.index((2, 3))].tolist() == pytest.approx([(2 - 4) / 5, (3 - 1) / 4])
    assert table[T.index((0, 0))].tolist() == pytest.approx([-4 / 5, -1 / 4])
    assert table[T.index(T.goal)].tolist() == [0.0, 0.0]


@pytest.mark.parametrize("obs", ["rectangle", "relative"])
def test_new_observations_are_valid_env_observations(obs):
    assert obs in OBSERVATIONS
    env = HopperEnv(T, num_envs=3, observation=obs, max_steps=10, start_mode="random")
    check_env_specs(env)
    td = env.reset()
    assert torch.equal(td["observation"], torch.as_tensor(observation_table(T, obs))[env.state])
