"""agent.fourier_octaves: the fixed Fourier-feature encoding in front of the Q network
(hopper_rl/agents/networks.py): its values, the stacked engine's network against the single
ones, checkpoints in the single network's format, one-line refusals, and a run that trains."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
import torch
from helpers import TINY, compose_cfg
from omegaconf import OmegaConf

from hopper_rl.agents import make_qnet
from hopper_rl.agents.group import StackedQNet
from hopper_rl.agents.networks import EncodedQNet, FourierFeatures
from hopper_rl.errors import HopperError
from hopper_rl.safe_load import load_data_only
from hopper_rl.train.engine import train


def _agent(**changes):
    agent = OmegaConf.create(OmegaConf.to_container(compose_cfg("agent=dqn").agent))
    for k, v in changes.items():
        agent[k] = v
    return agent


def test_encoding_values_are_the_input_then_its_octave_sines_and_cosines():
    x = torch.tensor([[0.3, -0.25]])
    out = FourierFeatures(3)(x)
    # [x0, x1, sin(π x0), sin(2π x0), sin(4π x0), the same for x1, then the cosines in that order]
    f = [math.pi, 2 * math.pi, 4 * math.pi]
    expected = [0.3, -0.25, *[math.sin(w * v) for v in (0.3, -0.25) for w in f],
                *[math.cos(w * v) for v in (0.3, -0.25) for w in f]]
    assert out.shape == (1, 14) and FourierFeatures(3).out_features(2) == 14
    torch.testing.assert_close(out[0], torch.tensor(expected), atol=1e-6, rtol=0)


@pytest.mark.parametrize("dueling", [False, True])
def test_encoded_network_has_the_bodys_parameters_only_and_a_wider_first_layer(dueling):
    net = make_qnet(_agent(fourier_octaves=3, dueling=dueling), 8)
    assert isinstance(net, EncodedQNet)
    first = next(m for m in net.body.modules() if isinstance(m, torch.nn.Linear))
    assert first.in_features == 8 * 7  # x plus 3 sines and 3 cosines per input
    keys = list(net.state_dict())
    assert keys and all(k.startswith("body.") for k in keys)  # the frequencies are not parameters
    assert make_qnet(_agent(fourier_octaves=0, dueling=dueling), 8).__class__ is not EncodedQNet


@pytest.mark.parametrize("dueling", [False, True])
def test_stacked_networks_equal_the_single_encoded_ones_and_export_their_state(dueling):
    agent = _agent(fourier_octaves=4, dueling=dueling, hidden=[6, 5])
    nets = []
    for seed in range(3):
        torch.manual_seed(seed)
        nets.append(make_qnet(agent, 4))
    stacked = StackedQNet(nets, "relu")
    x = torch.rand(3, 7, 4) * 2 - 1
    with torch.no_grad():
        expected = torch.stack([n(x[k]) for k, n in enumerate(nets)])
        torch.testing.assert_close(stacked(x), expected, atol=1e-5, rtol=1e-5)
    for k, n in enumerate(nets):  # agent k's slice loads into make_qnet and is agent k's network
        fresh = make_qnet(agent, 4)
        fresh.load_state_dict(stacked.state_dict_of(k))
        with torch.no_grad():
            torch.testing.assert_close(fresh(x[k]), n(x[k]))
    torch.testing.assert_close(stacked.flat_from([n.state_dict() for n in nets]), stacked.flat.detach())


def test_a_group_refuses_mixed_encodings():
    torch.manual_seed(0)
    nets = [make_qnet(_agent(fourier_octaves=2), 8), make_qnet(_agent(fourier_octaves=3), 8)]
    with pytest.raises(HopperError, match="^the agents of one group need the same agent.fourier_octaves$"):
        StackedQNet(nets, "relu")
    with pytest.raises(HopperError, match="^the agents of one group need the same agent.fourier_octaves$"):
        StackedQNet([make_qnet(_agent(), 8), nets[0]], "relu")


@pytest.mark.parametrize("value", [-1, 1.5, True])
def test_make_qnet_refuses_a_bad_octave_count(value):
    with pytest.raises(HopperError, match=r"^agent.fourier_octaves must be a non-negative integer, got "):
        make_qnet(_agent(fourier_octaves=value), 8)


def test_a_q_table_refuses_an_encoding():
    with pytest.raises(HopperError, match="^agent.fourier_octaves encodes a network's input; a Q table has none"):
        make_qnet(_agent(fourier_octaves=2, table=True), 1, num_states=5)


def test_training_with_the_encoding_writes_a_checkpoint_of_the_encoded_network(tmp_path):
    cfg = compose_cfg(*TINY, "agent=dqn", "agent.fourier_octaves=3", "agent.hidden=[16,16]",
                      "collector.total_frames=300", "agent.learning_starts=50", "eval.every_frames=100")
    s = train(cfg, tmp_path)
    assert s["frames"] == 300 and s["updates"] == 251
    state = load_data_only(tmp_path / "checkpoint.pt")["qnet"]
    net = make_qnet(cfg.agent, 8)
    net.load_state_dict(state)  # the checkpoint is the single encoded network's state
    assert net.body[0].in_features == 8 * 7


@pytest.mark.parametrize("value,message", [
    ("-2", "agent.fourier_octaves must be a non-negative integer, got -2"),
    # the typed schema refuses a boolean before the check does
    ("true", "agent.fourier_octaves=true: Value 'True' of type 'bool' could not be converted to Integer"),
])
def test_the_command_line_refuses_a_bad_octave_count_in_one_line(tmp_path, value, message):
    r = subprocess.run([sys.executable, "-m", "hopper_rl.run", *TINY, f"agent.fourier_octaves={value}",
                        f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1
