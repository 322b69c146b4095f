import copy
import itertools
from pathlib import Path

import pytest
import torch
from helpers import TINY, compose_cfg
from tensordict import TensorDict
from torch import nn
from torchrl.data import Categorical

from hopper_rl.agents import discounts, make_actor, make_loss, make_qnet, make_replay
from hopper_rl.agents.group import StackedQNet
from hopper_rl.train.engine import train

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
        loss, _ = make_loss(a, make_actor(net, SPEC))  # TorchRL's DQNLoss: the reference
        # make the target net differ from the evaluation net, identically for both variants
        with torch.no_grad():
            for p in loss.target_value_network_params.values(True, True):
                p.add_(torch.randn_like(p, generator=torch.Generator().manual_seed(p.numel())))
        # the engine's loss over the same online and target weights, a group of one
        stacked = StackedQNet([net], str(a.activation))
        engine, _ = make_loss(a, make_actor(stacked, SPEC), stacked)
        target_net = copy.deepcopy(net)
        with loss.target_value_network_params.to_module(loss.value_network):
            target_net.load_state_dict(net.state_dict())
        with torch.no_grad():
            engine.target_value_network_params.flatten_keys()["module.0.module.flat"].copy_(
                stacked.flat_from([target_net.state_dict()]))
        b = _batch()
        discount = discounts(float(a.gamma), b["next", "terminated"].squeeze(-1))
        y = engine.td_target(b["next", "reward"].squeeze(-1)[None], b["next", "observation"][None], discount[None])[0]
        loss(b)
        # DQNLoss's own squared TD error must match the engine's targets: (Q(s,a) - y)^2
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
    online = loss.value_network_params.flatten_keys()
    target = loss.target_value_network_params.flatten_keys()

    def same() -> bool:
        return all(torch.equal(online[k], target[k]) for k in online.keys())

    for call in range(1, 7):
        with torch.no_grad():
            for p in net.parameters():
                p.add_(0.1)
        updater.step()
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


# ---------------------------------------------------------------------------------------------
# The engine's loss through TorchRL's LossModule interface (forward) = DQNLoss, keys included
# ---------------------------------------------------------------------------------------------
def _reference_pair(agent, weights: bool, reward_key: str = "reward"):
    """The engine's GroupDQNLoss (a group of one) and TorchRL's DQNLoss over one network with one
    (perturbed) target."""
    torch.manual_seed(3)
    single = make_qnet(agent, 3)
    ref_net = copy.deepcopy(single)
    stacked = StackedQNet([single], str(agent.activation))
    engine, _ = make_loss(agent, make_actor(stacked, SPEC), stacked)
    ref, _ = make_loss(agent, make_actor(ref_net, SPEC))
    with torch.no_grad():
        for p in ref.target_value_network_params.values(True, True):
            p.add_(torch.randn_like(p))
        target_net = copy.deepcopy(ref_net)
        with ref.target_value_network_params.to_module(ref.value_network):
            target_net.load_state_dict(ref_net.state_dict())
        engine.target_value_network_params.flatten_keys()["module.0.module.flat"].copy_(
            stacked.flat_from([target_net.state_dict()]))
    for loss in (engine, ref):
        loss.set_keys(reward=reward_key)
    batch = _batch()
    batch["next", "terminated"][::3] = True
    if reward_key != "reward":
        batch["next", reward_key] = batch["next", "reward"] * 2 - 1
    if weights:
        batch["priority_weight"] = torch.rand(len(batch))
    return engine, stacked, ref, ref_net, batch


@pytest.mark.parametrize("name,reduction,weights,reward_key", [
    ("dqn", "mean", False, "reward"), ("double", "mean", True, "reward"),
    ("double_dueling", "mean", True, "learning_reward"), ("dueling", "sum", True, "reward"),
    ("double", "sum", False, "learning_reward")])
def test_engine_loss_forward_equals_torchrl_dqn_loss(name, reduction, weights, reward_key):
    agent = _agent(name)
    agent.loss_reduction = reduction
    engine, stacked, ref, ref_net, batch = _reference_pair(agent, weights, reward_key)
    b1, b2 = batch.clone().unsqueeze(0), batch.clone()
    out, expected = engine(b1)["loss"], ref(b2)["loss"]
    # float tolerance: the stacked net multiplies with bmm, TorchRL's with linear (another sum order)
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(b1["td_error"][0], b2["td_error"], rtol=1e-5, atol=1e-5)
    out.backward()
    expected.backward()
    grads = {n: p.grad for n, p in ref_net.named_parameters()}
    for n, g in stacked.state_dict_of(0, stacked.flat.grad).items():
        torch.testing.assert_close(g, grads[n], rtol=1e-5, atol=1e-6)


def test_training_core_reads_no_private_attribute_of_another_object():
    # TorchRL's private attributes (a collector's _carrier, a replay buffer's _sampler/_writer/_rng)
    # change without notice between releases; the training core uses public state_dicts instead
    # (a subclass overriding an interface hook, e.g. a Sampler's _empty, may call super()'s).
    import re

    import hopper_rl

    root = Path(hopper_rl.__file__).parent
    own = [root / "train" / n for n in ("engine.py", "sinks.py", "checkpoint.py", "stopping.py", "interrupt.py",
                                        "metrics.py", "evaluation.py", "inputs.py", "report.py")]
    own += [root / "agents" / n for n in ("loss.py", "learning.py", "networks.py", "replay.py", "__init__.py",
                                          "group.py", "batched.py", "segment_sampler.py")]
    private = re.compile(r"(?<![\w.])(?!self\b|cls\b|super\b)[A-Za-z_]\w*(?:\(\))?(?:\.\w+)*\._[a-z]\w*")
    hits = [f"{path.name}:{i}: {m.group(0)}" for path in own
            for i, line in enumerate(path.read_text().splitlines(), 1)
            for m in private.finditer(line.split("#")[0])]
    assert hits == []
