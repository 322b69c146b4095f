"""The DQN tutorial's reading of Table 2 (issue 22 §2, ``experiments/screens/tutorial.md``): each
choice as a key that changes exactly what it says, against TorchRL's PrioritizedSampler where TorchRL
has the reference, and the ``+preset=tutorial`` that sets them all."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import pytest
import torch
from helpers import TINY, compose_cfg
from tensordict import TensorDict
from torch import nn
from torchrl.data import LazyTensorStorage
from torchrl.data.replay_buffers.samplers import PrioritizedSampler

from hopper_rl.agents import anneal_beta, discounts, make_qnet
from hopper_rl.agents.batched import BatchedPrioritizedSampler
from hopper_rl.config import CONFIG_DIR
from hopper_rl.errors import HopperError
from hopper_rl.train import engine
from hopper_rl.train.engine import Job, Learners, Rovers, check_supported, train_group
from hopper_rl.train.inputs import prepare, validate


def _cfg(*overrides: str):
    return compose_cfg(*TINY, "collector.total_frames=1000", "eval.every_frames=500", *overrides)


def _linears(net: nn.Module) -> list[nn.Linear]:
    return [m for m in net.modules() if isinstance(m, nn.Linear)]


# -- agent.weight_init --------------------------------------------------------------------------------
@pytest.mark.parametrize("agent", ["dqn", "double_dueling"])
def test_tutorial_init_gives_weights_of_std_0_3_and_biases_0_1_reproducibly(agent):
    cfg = _cfg(f"agent={agent}", "agent.weight_init=tutorial", "agent.hidden=[300,300]")
    torch.manual_seed(7)
    net = make_qnet(cfg.agent, 8)
    weights = torch.cat([m.weight.detach().reshape(-1) for m in _linears(net)])
    assert weights.numel() > 90_000
    # 5 standard errors of a sample std (≈ σ / sqrt(2n)) and of a sample mean (σ / sqrt(n))
    assert float(weights.std()) == pytest.approx(0.3, abs=5 * 0.3 / (2 * weights.numel()) ** 0.5)
    assert abs(float(weights.mean())) < 5 * 0.3 / weights.numel() ** 0.5
    for m in _linears(net):  # every layer and head, the dueling value and advantage streams included
        assert torch.equal(m.bias, torch.full_like(m.bias, 0.1))
    torch.manual_seed(7)
    again = make_qnet(cfg.agent, 8)
    assert all(torch.equal(a, b) for a, b in zip(net.state_dict().values(), again.state_dict().values(), strict=True))
    torch.manual_seed(8)
    other = make_qnet(cfg.agent, 8)
    assert not torch.equal(_linears(net)[0].weight, _linears(other)[0].weight)


def test_torch_init_is_left_as_pytorchs_default():
    cfg = _cfg("agent=dqn", "agent.hidden=[300,300]")
    torch.manual_seed(7)
    net = make_qnet(cfg.agent, 8)
    torch.manual_seed(7)
    ref = nn.Linear(8, 300)  # the first layer, drawn first: torch's Kaiming-uniform, bound 1/sqrt(fan_in)
    first = _linears(net)[0]
    assert torch.equal(first.weight, ref.weight) and torch.equal(first.bias, ref.bias)
    assert float(_linears(net)[1].weight.detach().abs().max()) <= 1 / 300 ** 0.5


def test_the_engine_starts_each_agent_from_the_tutorial_init_under_its_seed(tmp_path):
    # no learning step within 100 frames: the final network is the initial one
    cfg = _cfg("agent=dqn", "agent.weight_init=tutorial", "collector.total_frames=100", "eval.every_frames=100")
    train_group([Job(cfg, tmp_path, "t", prepare(cfg))])
    saved = torch.load(tmp_path / "checkpoint.pt", weights_only=True)["qnet"]
    torch.manual_seed(int(cfg.seed))
    want = make_qnet(cfg.agent, 8).state_dict()
    assert saved.keys() == want.keys()
    assert all(torch.equal(saved[k], want[k]) for k in want)
    assert all(torch.equal(v, torch.full_like(v, 0.1)) for k, v in saved.items() if k.endswith("bias"))


# -- agent.terminal_mask --------------------------------------------------------------------------------
def test_discounts_mask_terminal_moves_only_with_terminal_mask():
    terminal = torch.tensor([False, True, False, True])
    assert discounts(0.9, terminal).tolist() == pytest.approx([0.9, 0.0, 0.9, 0.0])
    assert discounts(0.9, terminal, terminal_mask=False).tolist() == pytest.approx([0.9] * 4)


@pytest.mark.parametrize("mask", [True, False])
def test_td_target_of_a_goal_move_is_r_with_the_mask_and_r_plus_gamma_max_q_target_without(mask):
    cfg = _cfg("agent=dqn", f"agent.terminal_mask={str(mask).lower()}")
    job = Job(cfg, None, "t", prepare(cfg))
    torch.manual_seed(0)
    rovers = Rovers([job])
    learners = Learners([job], rovers)
    goal = rovers.flat_success.nonzero().flatten()
    assert len(goal) >= 1
    move = goal[:1]
    f = learners.fields.view(learners.transitions.index_select(0, move))
    reward, next_obs = f["reward"], f["next_obs"]
    assert float(reward) == pytest.approx(10.0)
    with torch.no_grad():  # a target net far from zero, so r and r + γ max Q differ visibly
        learners.loss.target.flat.add_(0.5)
    y = learners.td_target(reward[None], next_obs[None], f["discount"][None]).squeeze()
    q_next = learners.loss.target(next_obs[None])[0, 0]
    want = 10.0 if mask else 10.0 + 0.9 * float(q_next.max())
    assert float(y) == pytest.approx(want, rel=1e-6)
    assert abs(float(q_next.max())) > 0.1
    # the other moves keep γ (1 - terminated) either way; only terminal moves change
    d = learners.transitions[:, -1]
    term = rovers.flat_terminal
    assert torch.allclose(d[~term], torch.tensor(0.9))
    assert torch.allclose(d[term], torch.tensor(0.0 if mask else 0.9))


# -- replay.priority_clip, replay.new_priority: the batched sampler against TorchRL's ----------------------
def _torchrl(raw: torch.Tensor, alpha: float, beta: float, eps: float) -> tuple[PrioritizedSampler, LazyTensorStorage]:
    n = len(raw)
    storage = LazyTensorStorage(n)
    storage.set(torch.arange(n), TensorDict({"x": torch.zeros(n)}, [n]))
    sampler = PrioritizedSampler(n, alpha, beta, eps)
    sampler.update_priority(torch.arange(n), raw)
    return sampler, storage


def test_clipped_priorities_never_exceed_the_clip_and_sample_as_torchrl_on_pre_clipped_ones():
    n, alpha, beta, eps, clip = 64, 0.6, 0.4, 0.01, 1.0
    gen = torch.Generator().manual_seed(3)
    raw = torch.rand(n, generator=gen, dtype=torch.float64) * 4  # |δ| up to 4: most above the clip
    mine = BatchedPrioritizedSampler(1, n, alpha, beta, eps, block=8, clip=clip)
    for slot in range(n):
        mine.extend(slot)
    mine.update_priority(torch.arange(n)[None], raw[None])
    stored = mine.priority[0, :n]
    assert float(stored.max()) <= clip ** alpha
    assert torch.allclose(stored, (raw + eps).clamp(max=clip) ** alpha)
    assert int((stored == clip ** alpha).sum()) > n // 2
    # TorchRL's PrioritizedSampler has no clip: fed min(|δ|, clip - eps) it stores the same values
    ref, storage = _torchrl((raw.clamp(max=clip - eps)).float(), alpha, beta, eps)
    draws = 20_000
    ref_index, ref_info = ref.sample(storage, draws)
    index, info = mine.sample_from_uniform(torch.rand(1, draws, generator=gen, dtype=torch.float64), n)
    exact = stored / stored.sum()
    for got in (ref_index, index[0]):
        freq = torch.bincount(got, minlength=n).double() / draws
        assert 0.5 * float((freq - exact).abs().sum()) < 0.03
    weight_of = dict(zip(ref_index.tolist(), ref_info["priority_weight"].tolist(), strict=True))
    hits = 0
    for i, w in zip(index[0, :500].tolist(), info["priority_weight"][0, :500].tolist(), strict=True):
        if i in weight_of:
            assert w == pytest.approx(weight_of[i], rel=1e-4)
            hits += 1
    assert hits > 400
    # the default (no clip) is TorchRL's (p + eps)^alpha, unbounded
    free = BatchedPrioritizedSampler(1, n, alpha, beta, eps, block=8)
    free.update_priority(torch.arange(n)[None], raw[None])
    assert torch.allclose(free.priority[0, :n], (raw + eps) ** alpha)


def test_new_entries_get_the_largest_priority_in_the_memory_now_with_tree_and_the_largest_seen_by_default():
    # alpha = 1, eps = 0: stored = raw. Priorities 5, 0.2, 0.3, then the 5 updated down to 0.1:
    # the memory now holds at most 0.3, but 5 was seen.
    seen = BatchedPrioritizedSampler(1, 8, alpha=1.0, beta=0.4, eps=0.0, block=4)
    tree = BatchedPrioritizedSampler(1, 8, alpha=1.0, beta=0.4, eps=0.0, block=4, new_priority="tree")
    for s in (seen, tree):
        for slot in range(3):
            s.extend(slot)
        assert s.priority[0, :3].tolist() == [1.0, 1.0, 1.0]  # before any update: 1, as TorchRL's
        s.update_priority(torch.tensor([[0, 1, 2]]), torch.tensor([[5.0, 0.2, 0.3]], dtype=torch.float64))
        s.update_priority(torch.tensor([[0]]), torch.tensor([[0.1]], dtype=torch.float64))
        s.extend(3)
    assert seen.priority[0, 3].item() == 5.0
    assert tree.priority[0, 3].item() == pytest.approx(0.3)
    # TorchRL's sampler gives the largest ever set, as "seen" does
    ref, _ = _torchrl(torch.tensor([5.0, 0.2, 0.3]), 1.0, 0.4, 0.0)
    ref.update_priority(torch.tensor([0]), torch.tensor([0.1]))
    assert float(ref.default_priority) == 5.0
    # with the tutorial's clip the tree's largest is at most the clip, and falls with the memory
    clipped = BatchedPrioritizedSampler(1, 8, alpha=0.6, beta=0.4, eps=0.01, block=4, clip=1.0, new_priority="tree")
    clipped.extend(0)
    clipped.extend(1)
    clipped.update_priority(torch.tensor([[0, 1]]), torch.tensor([[7.0, 0.04]], dtype=torch.float64))
    clipped.extend(2)
    assert clipped.priority[0, 2].item() == pytest.approx(1.0)
    clipped.update_priority(torch.tensor([[0, 2]]), torch.tensor([[0.09, 0.19]], dtype=torch.float64))
    clipped.extend(3)
    assert clipped.priority[0, 3].item() == pytest.approx(0.2 ** 0.6)


@pytest.mark.parametrize(("new_priority", "clip"), [("seen", 1.0), ("tree", None), ("tree", 1.0)])
def test_prewriting_the_next_slot_in_an_update_equals_update_then_extend(new_priority, clip):
    # the engine's GroupReplayBuffer.update_priority(..., then_extend=cursor) path; falling priorities,
    # so the memory's largest falls too and a stale maximum would show
    gen = torch.Generator().manual_seed(5)
    a = BatchedPrioritizedSampler(3, 16, 0.6, 0.4, 0.01, block=4, clip=clip, new_priority=new_priority)
    b = BatchedPrioritizedSampler(3, 16, 0.6, 0.4, 0.01, block=4, clip=clip, new_priority=new_priority)
    for slot in range(16):
        a.extend(slot)
        b.extend(slot)
    fell = 0
    for t in range(60):
        index = torch.randint(0, 16, (3, 6), generator=gen)
        raw = torch.rand(3, 6, generator=gen, dtype=torch.float64) * 3 / (1 + t)
        slot = t % 16
        before = b.priority[:, :16].amax(1)
        a.update_priority(index, raw, then_extend=slot)
        b.update_priority(index, raw)
        b.extend(slot)
        fell += int((b.priority[:, slot] < before).sum())
        for key, value in b.state_dict().items():
            assert torch.equal(a.state_dict()[key], value), (t, key)
    assert (fell > 0) == (new_priority == "tree")  # "seen" never gives less than the largest ever set


@pytest.mark.parametrize("sampling", ["independent", "segments"])
def test_the_engine_builds_its_memory_with_the_clip_and_the_new_priority(sampling):
    cfg = _cfg("replay.priority_clip=1.0", "replay.new_priority=tree", f"replay.sampling={sampling}")
    job = Job(cfg, None, "t", prepare(cfg))
    torch.manual_seed(0)
    sampler = Learners([job], Rovers([job])).replay.sampler
    for slot in range(3):
        sampler.extend(slot)
    sampler.update_priority(torch.tensor([[0, 1, 2]]), torch.tensor([[50.0, 0.3, 0.2]], dtype=torch.float64))
    assert float(sampler.priority[0, 0]) == pytest.approx(1.0)  # min(50 + eps, 1) ** alpha
    sampler.update_priority(torch.tensor([[0]]), torch.tensor([[0.1]], dtype=torch.float64), then_extend=3)
    assert float(sampler.priority[0, 3]) == pytest.approx((0.3 + 1e-6) ** 0.6)  # the memory's largest now


# -- replay.beta_increment -----------------------------------------------------------------------------
def test_beta_rises_by_the_increment_per_minibatch_up_to_beta_end():
    replay = SimpleNamespace(beta=0.4, beta_end=1.0, beta_anneal_frames=None, beta_increment=0.001)
    holder = SimpleNamespace(sampler=SimpleNamespace(beta=None))
    assert anneal_beta(holder, replay, 999, 1000, samples=1) == pytest.approx(0.401)  # raised before the first draw
    assert holder.sampler.beta == pytest.approx(0.401)
    assert anneal_beta(holder, replay, 5, 1000, samples=300) == pytest.approx(0.7)  # not by frames
    assert anneal_beta(holder, replay, 5, 1000, samples=600) == pytest.approx(1.0)
    assert anneal_beta(holder, replay, 5, 1000, samples=10_000) == 1.0
    linear = SimpleNamespace(beta=0.4, beta_end=1.0, beta_anneal_frames=None, beta_increment=None)
    assert anneal_beta(holder, linear, 500, 1000, samples=1) == pytest.approx(0.7)  # the default: by frames
    with pytest.raises(HopperError, match="replay.beta_increment needs"):
        anneal_beta(holder, replay, 5, 1000)


def test_the_engine_raises_beta_once_per_learning_step(tmp_path, monkeypatch):
    calls = []

    def spy(buffer, replay, frames, total, samples=None):
        beta = anneal_beta(buffer, replay, frames, total, samples=samples)
        calls.append((samples, beta, buffer.sampler.beta))
        return beta

    monkeypatch.setattr(engine, "anneal_beta", spy)
    cfg = _cfg("replay.beta_increment=0.0005", "agent.learn_every=5")
    summary = train_group([Job(cfg, tmp_path, "t", prepare(cfg))])[0]
    assert summary["updates"] == 161 == len(calls)  # frames 200, 205, ..., 1000
    assert [c[0] for c in calls] == list(range(1, 162))
    assert calls[-1][1] == pytest.approx(0.4 + 0.0005 * 161) == calls[-1][2]


# -- checks, the loop's refusals, the preset ----------------------------------------------------------------
@pytest.mark.parametrize(("override", "message"), [
    ("agent.weight_init=xavier", "agent.weight_init must be one of"),
    ("replay.priority_clip=0", "replay.priority_clip must be > 0 or null, got 0"),
    ("replay.beta_increment=-0.001", "replay.beta_increment must be > 0 or null"),
    ("replay.new_priority=max", "replay.new_priority must be one of"),
])
def test_bad_tutorial_settings_are_one_line_errors(override, message):
    with pytest.raises(HopperError, match=message):
        validate(_cfg(override))


def test_a_non_boolean_terminal_mask_fails_at_composition():
    # agent.terminal_mask is typed bool in the agent's schema (hopper_rl/schema.py): Hydra refuses it
    with pytest.raises(Exception, match="terminal_mask"):
        _cfg("agent.terminal_mask=maybe")


def test_per_settings_on_a_uniform_memory_are_refused():
    with pytest.raises(HopperError, match=r"replay.priority_clip=1.0 needs replay=prioritized"):
        validate(_cfg("replay=uniform", "+replay.priority_clip=1.0"))


def test_a_bad_setting_exits_non_zero_with_one_line_and_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hopper_rl.run", *TINY, "agent.weight_init=xavier",
                        f"hydra.run.dir={tmp_path}"], capture_output=True, text=True, cwd=CONFIG_DIR + "/..")
    assert r.returncode != 0
    assert "agent.weight_init must be one of" in r.stderr
    assert "Traceback" not in r.stderr


def test_the_preset_sets_every_choice_of_the_tutorial_reading_and_the_engine_runs_it(tmp_path):
    cfg = _cfg("+preset=tutorial")
    a, r = cfg.agent, cfg.replay
    assert (a.learn_every, a.learning_starts, a.eps_anneal_per) == (5, 200, "update")
    assert (a.weight_init, a.terminal_mask) == ("tutorial", False)
    assert a.optimizer == "rmsprop_tf1"
    assert (a.torchrl.optimizer.rmsprop_tf1.alpha, a.torchrl.optimizer.rmsprop_tf1.eps) == (0.9, 1e-10)
    assert (r.kind, r.priority_clip, r.eps, r.beta, r.beta_increment, r.beta_end, r.new_priority, r.alpha) == (
        "prioritized", 1.0, 0.01, 0.4, 0.001, 1.0, "tree", 0.6)
    assert r.sampling == "segments"
    assert cfg.env.observation == "relative"
    # Table 2's values stay: the tutorial supplies the choices Table 2 does not state
    assert (a.gamma, a.lr, a.batch_size, r.size, a.target_update_interval, a.eps_anneal_steps) == (
        0.9, 0.0025, 32, 20000, 300, 3600)
    check_supported(cfg)
    summary = train_group([Job(cfg, tmp_path, "t", prepare(cfg))])[0]
    assert summary["updates"] == 161
    optim = torch.load(tmp_path / "checkpoint.pt", weights_only=True)["optimizer"]
    assert optim["param_groups"][0]["alpha"] == 0.9 and optim["param_groups"][0]["eps"] == 1e-10
    assert all(float(s["step"]) == 161 for s in optim["state"].values())  # TF1RMSprop's state, per layer


# -- agent.optimizer=rmsprop_tf1 --------------------------------------------------------------------------
def _quadratic_steps(opt_of, steps: int = 30) -> list[torch.Tensor]:
    p = nn.Parameter(torch.tensor([1.0, -2.0, 0.01], dtype=torch.float64))
    opt = opt_of([p])
    out = []
    for t in range(steps):
        opt.zero_grad()
        (((p - 0.5) ** 2) * torch.tensor([1.0, 3.0, 100.0 * (t % 3)], dtype=torch.float64)).sum().backward()
        opt.step()
        out.append(p.detach().clone())
    return out


def test_tf1_rmsprop_follows_tf1s_update_with_the_mean_square_from_one():
    from hopper_rl.agents.tf1_rmsprop import TF1RMSprop

    got = _quadratic_steps(lambda ps: TF1RMSprop(ps, lr=0.01))
    # TF1's ApplyRMSProp, by hand: ms <- 0.9 ms + 0.1 g², p <- p - lr g / sqrt(ms + 1e-10), ms from 1
    p, ms = [1.0, -2.0, 0.01], [1.0, 1.0, 1.0]
    for t, step in enumerate(got):
        scale = [1.0, 3.0, 100.0 * (t % 3)]
        for i in range(3):
            g = 2 * scale[i] * (p[i] - 0.5)
            ms[i] = 0.9 * ms[i] + 0.1 * g * g
            p[i] -= 0.01 * g / (ms[i] + 1e-10) ** 0.5
        assert step.tolist() == pytest.approx(p, rel=1e-12, abs=1e-15)
    # the first step is ~lr g, where torch's RMSprop at the same decay takes ~lr sign(g) / sqrt(0.1)
    torch_first = _quadratic_steps(lambda ps: torch.optim.RMSprop(ps, lr=0.01, alpha=0.9, eps=1e-10), 1)[0]
    assert abs(1.0 - float(got[0][0])) == pytest.approx(0.01 * 1.0 / (0.9 + 0.1) ** 0.5, rel=1e-9)
    assert abs(1.0 - float(torch_first[0])) == pytest.approx(0.01 / 0.1 ** 0.5, rel=1e-6)


def test_tf1_rmsprop_is_torchs_rmsprop_started_from_a_mean_square_of_one_when_eps_is_zero():
    from hopper_rl.agents.tf1_rmsprop import TF1RMSprop

    def torch_from_ones(params):
        opt = torch.optim.RMSprop(params, lr=0.01, alpha=0.9, eps=0.0, foreach=False)
        start = {"step": torch.tensor(0.0), "square_avg": torch.ones(3, dtype=torch.float64)}
        opt.load_state_dict({"state": {0: start}, "param_groups": opt.state_dict()["param_groups"]})
        return opt

    ours = _quadratic_steps(lambda ps: TF1RMSprop(ps, lr=0.01, eps=0.0))
    reference = _quadratic_steps(torch_from_ones)
    for a, b in zip(ours, reference, strict=True):
        assert torch.allclose(a, b, rtol=1e-12, atol=0)


def test_tf1_rmsprop_refuses_what_it_does_not_do():
    from hopper_rl.agents.tf1_rmsprop import TF1RMSprop

    p = [nn.Parameter(torch.zeros(2))]
    with pytest.raises(HopperError, match="rmsprop_tf1 does not support momentum, centered"):
        TF1RMSprop(p, momentum=0.9, centered=True)
    with pytest.raises(HopperError, match="needs lr > 0, 0 <= alpha < 1"):
        TF1RMSprop(p, alpha=1.0)
