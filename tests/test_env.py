import numpy as np
import pytest
import torch
from conftest import random_levels
from tensordict import TensorDict
from torchrl.envs import check_env_specs

from hopper_rl.env import HopperEnv, Rewards, transition_table
from hopper_rl.env.observations import observation_table
from hopper_rl.oracle import build_model
from hopper_rl.terrain import Terrain, discrete


@pytest.mark.parametrize("n", [1, 7])
@pytest.mark.parametrize("obs", ["vertices", "onehot", "patch"])
def test_specs(n, obs):
    env = HopperEnv(discrete(), num_envs=n, observation=obs, max_steps=20, start_mode="random")
    check_env_specs(env)


def test_vertices_observation_is_the_four_corners():
    t = Terrain(np.zeros((4, 5), dtype=int), (0, 0), (4, 3))
    table = observation_table(t, "vertices")
    s = t.index((2, 1))
    # corners (2,1),(3,1),(2,2),(3,2) scaled by (W=5, H=4) to [-1, 1]
    expected = [2 * 2 / 5 - 1, 2 * 1 / 4 - 1, 2 * 3 / 5 - 1, 2 * 1 / 4 - 1,
                2 * 2 / 5 - 1, 2 * 2 / 4 - 1, 2 * 3 / 5 - 1, 2 * 2 / 4 - 1]
    assert table[s].tolist() == pytest.approx(expected)


@pytest.mark.parametrize("seed", range(25))
@pytest.mark.parametrize("off_map", ["blocked", "hazard"])
def test_env_steps_agree_with_oracle(seed, off_map):
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(1, 7)), int(rng.integers(2, 7))
    t = Terrain(random_levels(rng, h, w), (0, 0), (w - 1, h - 1))
    rewards = Rewards(walk=-0.01, roll=-0.05, hop=-0.1, goal=10.0, hazard=-5.0)
    model = build_model(t, rewards, off_map)
    n = h * w * 4
    env = HopperEnv(t, num_envs=n, rewards=rewards, off_map=off_map, max_steps=100)
    env.reset()
    states = torch.arange(h * w).repeat_interleave(4)
    actions = torch.arange(4).repeat(h * w)
    env.state = states.clone()
    out = env.step(TensorDict({"action": actions}, batch_size=[n]))["next"]
    expected_cells = [t.cell(int(model.next_state[s, a])) for s, a in zip(states, actions, strict=True)]
    assert [tuple(c) for c in out["cell"].tolist()] == expected_cells
    assert out["reward"].squeeze(-1).tolist() == pytest.approx(
        model.reward[states, actions].tolist(), abs=1e-6)
    assert out["terminated"].squeeze(-1).tolist() == model.terminal[states, actions].tolist()
    tab = transition_table(t.levels, t.goal, rewards, off_map)
    assert np.array_equal(tab.kind, model.kind) and np.array_equal(tab.next_state, model.next_state)


def test_truncation_is_distinct_from_termination():
    t = Terrain(np.zeros((3, 3), dtype=int), (0, 0), (2, 2))
    env = HopperEnv(t, num_envs=2, max_steps=3)
    td = env.reset()
    for _ in range(3):  # bump into the top wall: never terminates
        td["action"] = torch.tensor([0, 0])
        td = env.step(td)["next"]
    assert td["truncated"].all() and not td["terminated"].any() and td["done"].all()


def test_partial_reset_keeps_other_rovers():
    t = Terrain(np.zeros((1, 4), dtype=int), (0, 0), (2, 0))
    env = HopperEnv(t, num_envs=2, max_steps=50)
    td = env.reset()
    td["action"] = torch.tensor([3, 3])  # right
    td = env.step(td)["next"]
    td["action"] = torch.tensor([3, 2])  # rover 0 reaches the goal, rover 1 goes back
    td = env.step(td)["next"]
    assert td["terminated"].squeeze(-1).tolist() == [True, False]
    assert td["reward"].squeeze(-1).tolist() == pytest.approx([10.0, 0.0])
    td["_reset"] = td["done"].clone()
    td = env.reset(td)
    assert td["cell"].tolist() == [[0, 0], [0, 0]]  # rover 0 restarted, rover 1 was at 0 already
    assert env.steps.tolist() == [0, 2]


def test_seeded_random_starts_reproduce():
    def starts(seed):
        env = HopperEnv(discrete(), num_envs=16, start_mode="random")
        env.set_seed(seed)
        return env.reset()["cell"].tolist()

    assert starts(3) == starts(3)
    assert starts(3) != starts(4)
    goal = list(discrete().goal)
    assert goal not in starts(5)


def test_rollout_with_collector_style_autoreset():
    env = HopperEnv(discrete(), num_envs=4, max_steps=5)
    torch.manual_seed(0)
    td = env.rollout(12, break_when_any_done=False)
    assert td.shape == (4, 12)
    assert td["next", "done"].any()
