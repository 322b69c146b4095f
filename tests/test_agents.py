import copy
import itertools
from pathlib import Path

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


# ---------------------------------------------------------------------------------------------
# The learning step, exactly: PlainDQNLoss = DQNLoss, PER priorities, β schedule, target copies
# ---------------------------------------------------------------------------------------------
def _reference_pair(agent, weights: bool, reward_key: str = "reward"):
    """PlainDQNLoss and TorchRL's DQNLoss over one network with one (perturbed) target."""
    torch.manual_seed(3)
    qnet = make_qnet(agent, 3)
    plain, _ = make_loss(agent, make_actor(qnet, SPEC), qnet)
    ref_net = copy.deepcopy(qnet)
    ref, _ = make_loss(agent, make_actor(ref_net, SPEC))
    with torch.no_grad():
        for p in plain.target_value_network_params.values(True, True):
            p.add_(torch.randn_like(p))
        ref.target_value_network_params.update_(plain.target_value_network_params.clone())
    for loss in (plain, ref):
        loss.set_keys(reward=reward_key)
    batch = _batch()
    batch["next", "terminated"][::3] = True
    if reward_key != "reward":
        batch["next", reward_key] = batch["next", "reward"] * 2 - 1
    if weights:
        batch["priority_weight"] = torch.rand(len(batch))
    return plain, qnet, ref, ref_net, batch


@pytest.mark.parametrize("name,reduction,weights,reward_key", [
    ("dqn", "mean", False, "reward"), ("double", "mean", True, "reward"),
    ("double_dueling", "mean", True, "learning_reward"), ("dueling", "sum", True, "reward"),
    ("double", "sum", False, "learning_reward")])
def test_plain_dqn_loss_equals_torchrl_dqn_loss(name, reduction, weights, reward_key):
    agent = _agent(name)
    agent.loss_reduction = reduction
    plain, qnet, ref, ref_net, batch = _reference_pair(agent, weights, reward_key)
    b1, b2 = batch.clone(), batch.clone()
    out, expected = plain(b1)["loss"], ref(b2)["loss"]
    torch.testing.assert_close(out, expected, rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(b1["td_error"], b2["td_error"], rtol=1e-6, atol=1e-7)
    out.backward()
    expected.backward()
    for p, q in zip(qnet.parameters(), ref_net.parameters(), strict=True):
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("name,weights", [("double_dueling", True), ("dqn", False)])
def test_plain_dqn_loss_on_a_rovers_by_steps_batch_equals_dqn_loss_on_the_flat_batch(name, weights):
    # a (rovers, steps) batch: the Q values are (4, 4, 4), so only the last dimension is the action's
    plain, qnet, ref, ref_net, batch = _reference_pair(_agent(name), weights)
    b2 = batch.clone()
    b1 = batch.clone().reshape(4, 4)
    out, expected = plain(b1)["loss"], ref(b2)["loss"]
    torch.testing.assert_close(out, expected, rtol=1e-6, atol=1e-7)
    assert b1["td_error"].shape == (4, 4, 1)
    torch.testing.assert_close(b1["td_error"].reshape(16, 1), b2["td_error"], rtol=1e-6, atol=1e-7)


def test_plain_dqn_loss_target_follows_hard_update_and_checkpoint_loads():
    agent = _agent("double_dueling")
    agent.target_update_interval = 2
    qnet = make_qnet(agent, 3)
    loss, updater = make_loss(agent, make_actor(qnet, SPEC), qnet)
    x = torch.randn(5, 3)
    with torch.no_grad():
        for p in qnet.parameters():
            p.add_(0.5)
    assert not torch.equal(loss.nets.target(x), qnet(x))
    updater.step()
    updater.step()  # call K = 2: HardUpdate copies in place into the tensors the target net uses
    assert torch.equal(loss.nets.target(x), qnet(x))
    saved = {k: v + 1.0 for k, v in loss.target_value_network_params.state_dict().items()}
    loss.load_target_state_dict(saved)
    assert not torch.equal(loss.nets.target(x), qnet(x))
    assert all(torch.equal(a, b) for a, b in zip(loss.nets.target.state_dict().values(), saved.values(), strict=True))


def _run(*overrides: str):
    """A loop Run on the tiny map (no files written: it never enters run_loop)."""
    from hopper_rl.train.build import build
    from hopper_rl.train.inputs import prepare
    from hopper_rl.train.interrupt import StopOnSignal
    from hopper_rl.train.loop import Run, Settings
    from hopper_rl.train.state import RunState

    cfg = compose_cfg("agent=double_dueling", "replay=prioritized", *TINY, "agent.learning_starts=0", *overrides)
    inputs = prepare(cfg)
    torch.manual_seed(0)
    parts = build(cfg, inputs)
    s = Settings.of(cfg)
    return Run(cfg, s, Path("/nonexistent"), "test", inputs, parts,
               RunState(1, inputs.terrain.start, s.eval_every, s.ckpt_every), StopOnSignal())


def _fill(run, n: int) -> TensorDict:
    """n hand-made transitions (states i mod cells, actions i mod 4) from the environment's own tables."""
    env = run.parts.env
    s = torch.arange(n) % env.observations.shape[0]
    a = torch.arange(n) % 4
    nxt, r, term = env.transition(s, a)
    obs = env.observations
    batch = TensorDict({"observation": obs[s], "action": a, "cell": env.cells[s],
                        "next": {"observation": obs[nxt], "reward": r.unsqueeze(-1), "terminated": term.unsqueeze(-1),
                                 "done": term.unsqueeze(-1)}}, batch_size=[n])
    run.parts.buffer.extend(batch.select(*run.parts.keys))
    return batch


def test_one_learning_step_sets_priorities_to_abs_td_error_plus_eps_to_alpha():
    from hopper_rl.train import loop

    run = _run("agent.batch_size=8", "agent.target_update_interval=1000")
    parts, rcfg = run.parts, run.cfg.replay
    batch = _fill(run, 12)
    batch["next", "terminated"][0] = True  # one terminal row, hand-set: no bootstrap for it
    parts.buffer.storage.set(0, batch[0].select(*parts.keys))
    qnet, target = copy.deepcopy(parts.qnet), copy.deepcopy(parts.loss.nets.target)
    with torch.no_grad():  # independently: y = r + γ (1 - term) Q_target(s', argmax_a Q(s', a)) (Double DQN)
        q_sa = qnet(batch["observation"]).gather(-1, batch["action"].unsqueeze(-1)).squeeze(-1)
        a_star = qnet(batch["next", "observation"]).argmax(-1, keepdim=True)
        best = target(batch["next", "observation"]).gather(-1, a_star).squeeze(-1)
        y = batch["next", "reward"].squeeze(-1) + 0.9 * (~batch["next", "terminated"].squeeze(-1)).float() * best
    expected = ((q_sa - y).abs() + float(rcfg.eps)) ** float(rcfg.alpha)
    sampled = []
    real_sample = parts.buffer.sample
    parts.buffer.sample = lambda: sampled.append(real_sample()) or sampled[-1]
    tree = lambda: parts.buffer.sampler.state_dict()["_sum_tree"]  # noqa: E731
    before = torch.tensor([tree()[i] for i in range(12)])
    loop.learn(run)
    assert run.state.progress.updates == 1 and len(sampled) == 1
    idx = sampled[0]["index"].unique().tolist()
    after = torch.tensor([tree()[i] for i in range(12)])
    for i in range(12):
        if i in idx:
            assert after[i].item() == pytest.approx(expected[i].item(), rel=1e-5), i
        else:
            assert after[i] == before[i], i  # not sampled: not touched
    assert 0 < len(idx) < 12 and not torch.allclose(after[idx], before[idx])


@pytest.mark.parametrize("anneal", [None, 400])
def test_beta_is_annealed_from_start_to_end_over_the_run(anneal):
    from hopper_rl.train import loop

    run = _run("collector.total_frames=1000", f"replay.beta_anneal_frames={'null' if anneal is None else anneal}")
    _fill(run, 40)
    beta, end = float(run.cfg.replay.beta), float(run.cfg.replay.beta_end)
    horizon = anneal or 1000
    for frames, want in [(0, beta), (horizon // 2, (beta + end) / 2), (horizon, end), (1000, end)]:
        run.state.progress.frames = frames
        loop.learn(run)
        assert run.parts.buffer.sampler.beta == pytest.approx(want, abs=1e-12), frames
    assert beta < end


def test_target_equals_online_exactly_at_calls_k_2k_and_differs_between():
    from hopper_rl.train import loop

    k = 3
    run = _run(f"agent.target_update_interval={k}", "agent.batch_size=8")
    _fill(run, 40)
    parts = run.parts
    online = lambda: list(parts.qnet.parameters())  # noqa: E731
    targets = {"loss params": lambda: list(parts.loss.target_value_network_params.values(True, True)),
               "plain target net": lambda: list(parts.loss.nets.target.parameters()),
               "Qtarget scorer": lambda: list(parts.target_values.target.parameters())}
    for call in range(1, 3 * k + 2):
        loop.learn(run)
        for name, params in targets.items():
            same = all(torch.equal(p, q) for p, q in zip(online(), params(), strict=True))
            assert same == (call % k == 0), (name, call)


def test_training_core_reads_no_private_attribute_of_another_object():
    # TorchRL's private attributes (a collector's _carrier, a replay buffer's _sampler/_writer/_rng)
    # change without notice between releases; the training core uses public state_dicts instead.
    import re

    import hopper_rl

    root = Path(hopper_rl.__file__).parent
    own = [root / "train" / n for n in ("build.py", "loop.py", "state.py", "sinks.py", "checkpoint.py",
                                        "metrics.py", "evaluation.py", "inputs.py", "report.py")]
    own += [root / "agents" / n for n in ("loss.py", "learning.py", "networks.py", "replay.py", "__init__.py")]
    private = re.compile(r"(?<![\w.])(?!self\b|cls\b)[A-Za-z_]\w*(?:\(\))?(?:\.\w+)*\._[a-z]\w*")
    hits = [f"{path.name}:{i}: {m.group(0)}" for path in own
            for i, line in enumerate(path.read_text().splitlines(), 1)
            for m in private.finditer(line.split("#")[0])]
    assert hits == []


@pytest.mark.parametrize("stored,updates", [(7, 0), (8, 2)])
def test_learning_starts_once_the_buffer_holds_learning_starts_transitions(stored, updates):
    from hopper_rl.train import loop

    # learning_starts=0 is raised to the batch size (8): 7 stored transitions are too few, 8 are enough
    run = _run("agent.batch_size=8", "agent.updates_per_batch=2")
    assert run.settings.learning_starts == 8
    _fill(run, stored)
    loop.learn(run)
    assert run.state.progress.updates == updates


def test_learn_sums_the_losses_of_its_steps():
    from hopper_rl.train import loop

    run = _run("agent.batch_size=8", "agent.updates_per_batch=3")
    _fill(run, 40)
    seen = []
    run.parts.loss.register_forward_hook(lambda mod, args, out: seen.append(float(out["loss"].detach())))
    loop.learn(run)
    loop.learn(run)
    assert len(seen) == 6 and len(set(seen)) > 1
    assert run.state.progress.loss_sum == sum(seen)


@pytest.mark.parametrize("dedup", [True, False])
def test_learn_weights_duplicate_cell_actions_of_each_minibatch(dedup):
    from hopper_rl.train import loop

    # uniform replay: the only sample weight is the duplicates' 1 / copies of (cell, action)
    run = _run("replay=uniform", "agent.batch_size=16", "agent.updates_per_batch=2",
               f"agent.dedup_weights={str(dedup).lower()}")
    assert run.settings.dedup is dedup
    _fill(run, 16)  # 16 distinct (cell, action), 16 draws with replacement: duplicates
    seen = []
    run.parts.loss.register_forward_pre_hook(lambda mod, args: seen.append(args[0].clone()))
    loop.learn(run)
    assert len(seen) == 2
    for sample in seen:
        if not dedup:
            assert "priority_weight" not in sample.keys()
            continue
        pairs = [(tuple(c), a) for c, a in zip(sample["cell"].tolist(), sample["action"].tolist(), strict=True)]
        want = torch.tensor([1.0 / pairs.count(p) for p in pairs])
        assert torch.equal(sample["priority_weight"], want)
        assert want.min() < 1.0
