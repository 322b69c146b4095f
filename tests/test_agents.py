import copy
import itertools

import pytest
import torch
from helpers import TINY, compose_cfg
from tensordict import TensorDict
from torch import nn
from torchrl.data import Categorical

from hopper_rl.agents import TargetValues, make_actor, make_loss, make_qnet, make_replay
from hopper_rl.train.loop import train

SPEC = Categorical(4, shape=(), dtype=torch.int64)


def _agent(name: str):
    return compose_cfg(f"agent={name}").agent


@pytest.mark.parametrize("agent,replay", list(itertools.product(
    ["dqn", "double", "dueling", "double_dueling"], ["uniform", "prioritized"])))
def test_every_agent_and_replay_trains(agent, replay, tmp_path):
    cfg = compose_cfg(f"agent={agent}", f"replay={replay}", *TINY, "collector.total_frames=300",
                      "agent.learning_starts=50", "eval.every_frames=100")
    s = train(cfg, tmp_path)
    assert s["frames"] == 300 and s["updates"] == 251
    assert s["agent"] == agent and s["replay"] == replay
    assert (tmp_path / "checkpoint.pt").exists() and (tmp_path / "episodes.csv").exists()


def test_paper_defaults():
    cfg = compose_cfg()
    a, r = cfg.agent, cfg.replay
    assert (a.batch_size, r.size, a.gamma, a.lr, a.optimizer) == (32, 20000, 0.9, 0.0025, "rmsprop")
    assert (a.eps_init, a.eps_end, a.eps_anneal_steps, a.target_update_interval) == (1.0, 0.1, 3600, 300)
    assert list(a.hidden) == [15, 15] and a.activation == "relu" and cfg.env.observation == "vertices"
    net = make_qnet(a, 8)
    linears = [m for m in net.modules() if isinstance(m, nn.Linear)]
    assert all(m.out_features in (15, 4, 1) for m in linears)
    assert any(isinstance(m, nn.ReLU) for m in net.modules())


def test_dueling_head_has_separate_value_and_advantage_streams():
    net = make_qnet(_agent("dueling"), 8)
    assert net.value is not net.advantage
    x = torch.randn(5, 8)
    feats = net.features(x)
    v, adv = net.value(feats), net.advantage(feats)
    assert v.shape == (5, 1) and adv.shape == (5, 4)
    torch.testing.assert_close(net(x), v + adv - adv.mean(-1, keepdim=True))
    assert not any(isinstance(m, nn.Linear) and m.out_features == 1 for m in make_qnet(_agent("dqn"), 8).modules())


def _batch(obs_dim: int = 3) -> TensorDict:
    torch.manual_seed(0)
    n = 16
    return TensorDict({
        "observation": torch.randn(n, obs_dim), "action": torch.randint(4, (n,)),
        "next": {"observation": torch.randn(n, obs_dim), "reward": torch.randn(n, 1),
                 "done": torch.zeros(n, 1, dtype=torch.bool), "terminated": torch.zeros(n, 1, dtype=torch.bool)},
    }, batch_size=[n])


def test_double_dqn_target_differs_from_dqn():
    torch.manual_seed(1)
    agent = _agent("dqn")
    qnet = make_qnet(agent, 3)
    losses = {}
    for double in (False, True):
        a = copy.deepcopy(agent)
        a.double = double
        net = copy.deepcopy(qnet)
        loss, _ = make_loss(a, make_actor(net, SPEC))
        # make the target net differ from the evaluation net, identically for both variants
        with torch.no_grad():
            for p in loss.target_value_network_params.values(True, True):
                p.add_(torch.randn_like(p, generator=torch.Generator().manual_seed(p.numel())))
        tv = TargetValues(loss, net, float(a.gamma))
        b = _batch()
        y = tv(b["next", "reward"].squeeze(-1), b["next", "observation"], b["next", "terminated"].squeeze(-1))
        loss(b)
        # DQNLoss's own squared TD error must match our targets: (Q(s,a) - y)^2
        q_sa = net(b["observation"]).gather(-1, b["action"].unsqueeze(-1)).squeeze(-1)
        torch.testing.assert_close(b["td_error"].squeeze(-1), (q_sa - y).pow(2).detach(), rtol=1e-4, atol=1e-5)
        losses[double] = y
    # Eq. 13: choosing a* with the evaluation net changes the target
    assert not torch.allclose(losses[False], losses[True])
    assert (losses[False] >= losses[True] - 1e-6).all()  # max over the target net is an upper bound


def test_hard_update_copies_every_k_learning_steps():
    a = _agent("dqn")
    a.target_update_interval = 3
    net = make_qnet(a, 3)
    loss, updater = make_loss(a, make_actor(net, SPEC))
    tv = TargetValues(loss, net, 0.9)

    def same() -> bool:
        return all(torch.equal(p, q) for p, q in zip(net.parameters(), tv.target.parameters(), strict=True))

    for call in range(1, 7):
        with torch.no_grad():
            for p in net.parameters():
                p.add_(0.1)
        updater.step()
        if call % 3 == 0:
            tv.sync()
        assert same() == (call % 3 == 0), call


@pytest.mark.parametrize("seed", range(20))
def test_prioritized_replay_samples_by_priority_and_updates_priorities(seed):
    cfg = compose_cfg("replay=prioritized")
    rb = make_replay(cfg.replay, batch_size=64, seed=seed)
    rb.extend(TensorDict({"observation": torch.arange(100.0).unsqueeze(-1)}, batch_size=[100]))
    prio = torch.full((100,), 1e-3)
    # P(7) = 1e4^0.6 / (1e4^0.6 + 99 * 1e-3^0.6) = 0.994: about 0.4 of 64 draws miss it, and more
    # than 6 misses (below 0.9) has probability ~1e-7. (With 100.0, P(7) = 0.91 sat at the
    # threshold and 8 of seeds 0-19 failed.) Uniform sampling would give 0.01.
    prio[7] = 1e4
    rb.update_priority(torch.arange(100), prio)
    s = rb.sample()
    assert (s["index"] == 7).float().mean() > 0.9
    assert "priority_weight" in s.keys()
    # after an update from td_error, the favourite changes
    s.set("td_error", torch.where(s["index"] == 7, 1e-6, 1.0))
    rb.update_tensordict_priority(s)
    s2 = rb.sample()
    assert (s2["index"] == 7).float().mean() < 0.5


def test_uniform_replay_is_not_prioritized():
    rb = make_replay(compose_cfg("replay=uniform").replay, batch_size=8)
    assert type(rb).__name__ == "TensorDictReplayBuffer"
