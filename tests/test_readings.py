"""The readings the paper leaves open, as options (issue 11 §2): observations and network forms.
Exact values on hand-made maps and hand-set networks."""


import math

import numpy as np
import pytest
import torch
from helpers import compose_cfg
from hydra.errors import HydraException
from omegaconf import OmegaConf
from torch import nn
from torchrl.envs import check_env_specs
from torchrl.modules.models import DuelingMlpDQNet

from hopper_rl.agents import make_qnet
from hopper_rl.agents.networks import PaperDuelingMlpDQNet, count_height_levels
from hopper_rl.env import HopperEnv
from hopper_rl.env.observations import OBSERVATIONS, observation_table
from hopper_rl.errors import HopperError
from hopper_rl.terrain import Terrain, discrete
from hopper_rl.train.inputs import validate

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


# -- networks --------------------------------------------------------------------------------
def _agent(*overrides: str):
    return compose_cfg("agent=double_dueling", *overrides).agent


def _hand_set(net: DuelingMlpDQNet) -> DuelingMlpDQNet:
    (feat,) = [m for m in net.features.modules() if isinstance(m, nn.Linear)]
    (value,) = [m for m in net.value.modules() if isinstance(m, nn.Linear)]
    (adv,) = [m for m in net.advantage.modules() if isinstance(m, nn.Linear)]
    with torch.no_grad():
        feat.weight.copy_(torch.eye(2))
        feat.bias.zero_()
        value.weight.copy_(torch.tensor([[1.0, 1.0]]))
        value.bias.fill_(0.5)
        adv.weight.copy_(torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.0, 0.0]]))
        adv.bias.copy_(torch.tensor([0.0, 0.0, 0.0, 1.0]))
    return net


def test_dueling_forms_on_a_hand_set_network():
    x = torch.tensor([[1.0, 2.0], [-1.0, 3.0]])
    # features relu(x) = [1, 2] and [0, 3]; V = f1 + f2 + 0.5; A = [f1, f2, f1 + f2, 1]
    paper = _hand_set(make_qnet(_agent("agent.dueling_form=paper", "agent.hidden=[2]"), 2))
    mean = _hand_set(make_qnet(_agent("agent.hidden=[2]"), 2))
    assert type(paper) is PaperDuelingMlpDQNet and type(mean) is DuelingMlpDQNet
    assert paper(x).tolist() == [[4.5, 5.5, 6.5, 4.5], [3.5, 6.5, 6.5, 4.5]]  # V + A
    assert mean(x).tolist() == [[2.75, 3.75, 4.75, 2.75], [1.75, 4.75, 4.75, 2.75]]  # V + A - mean(A)


def test_paper_form_has_the_same_parameters_as_the_default():
    a, b = make_qnet(_agent(), 8), make_qnet(_agent("agent.dueling_form=paper"), 8)
    assert {k: v.shape for k, v in a.state_dict().items()} == {k: v.shape for k, v in b.state_dict().items()}
    b.load_state_dict(a.state_dict())  # a mean-form checkpoint loads into the paper form and back


def _linear_layers(net: nn.Module) -> int:
    return sum(isinstance(m, nn.Linear) for m in net.modules())


@pytest.mark.parametrize(("k", "layers"), [(1, 5), (2, 3), (3, 2), (5, 1), (9, 1)])
def test_layers_per_levels_rule(k, layers):
    levels = np.array([[-1, 0, 1], [2, 3, 3]])  # spans 5 height levels
    assert count_height_levels(levels) == 5
    agent = _agent(f"agent.layers_per_levels={k}", "agent.dueling=false")
    net = make_qnet(agent, 8, height_levels=count_height_levels(levels))
    assert _linear_layers(net) == layers + 1  # hidden layers + the output layer
    widths = [m.out_features for m in net.modules() if isinstance(m, nn.Linear)]
    assert widths == [15] * layers + [4]
    assert layers == max(1, math.ceil(5 / k))


def test_layers_per_levels_on_the_project_maps():
    t = discrete()
    n = count_height_levels(t.levels)
    assert n == int(t.levels.max() - t.levels.min()) + 1
    net = make_qnet(_agent("agent.layers_per_levels=2"), 8, height_levels=n)  # dueling: features + V + A
    hidden = [m for m in net.features.modules() if isinstance(m, nn.Linear)]
    assert len(hidden) == max(1, math.ceil(n / 2)) and all(m.out_features == 15 for m in hidden)


def test_network_defaults_are_unchanged():
    agent = _agent()
    assert agent.dueling_form == "mean" and agent.layers_per_levels is None
    net = make_qnet(agent, 8)
    assert type(net) is DuelingMlpDQNet
    assert [m.out_features for m in net.modules() if isinstance(m, nn.Linear)] == [15, 15, 4, 1]


def test_network_options_are_validated():
    with pytest.raises(HopperError, match="agent.dueling_form must be one of"):
        make_qnet(OmegaConf.merge(_agent(), {"dueling_form": "max"}), 8)
    with pytest.raises(HopperError, match="needs the map's number of height levels"):
        make_qnet(_agent("agent.layers_per_levels=2"), 8)
    with pytest.raises(HopperError, match="agent.dueling_form must be one of"):
        validate(compose_cfg("agent.dueling_form=max"))
    for bad in ("0", "-1"):
        with pytest.raises(HopperError, match="agent.layers_per_levels must be a positive integer"):
            validate(compose_cfg(f"agent.layers_per_levels={bad}"))
    for bad in ("1.5", "true"):  # not an integer: the schema refuses it while composing
        with pytest.raises(HydraException, match=f"Error merging override agent.layers_per_levels={bad}"):
            compose_cfg(f"agent.layers_per_levels={bad}")


@pytest.mark.parametrize("override", ["agent.dueling_form=paper", "agent.layers_per_levels=2",
                                      "replay.sampling=segments", "env.slip=0.1"])
def test_vectorised_engine_runs_the_readings(override):
    from hopper_rl.train.engine import check_supported

    # the update itself: tests/test_vectorized.py; sampling and slip: tests/test_vectorized_readings.py
    check_supported(compose_cfg(override))
