"""Many seeds in one process (``hydra/launcher=vectorized``): the batched parts against TorchRL's
single-agent ones, determinism, independence of the agents, the CLI's per-job directories."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import run_module
from helpers import TINY, compose_cfg
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage
from torchrl.data.replay_buffers.samplers import PrioritizedSampler
from torchrl.objectives import DQNLoss, HardUpdate

from analysis.stats import fisher_exact_p, mann_whitney_p
from hopper_rl.agents import make_actor, make_loss, make_optimizer, make_qnet
from hopper_rl.agents.batched import BatchedPrioritizedSampler
from hopper_rl.agents.group import BatchedUniformSampler, GroupReplayBuffer, StackedQNet
from hopper_rl.agents.networks import count_height_levels
from hopper_rl.env import make_env
from hopper_rl.train.engine import Job, Learners, Rovers, job_status, train_group
from hopper_rl.train.inputs import prepare

TIMING = ("wall_seconds", "frames_per_second", "vectorized")
FRAMES = ["collector.total_frames=1500", "eval.every_frames=500", "agent.learning_starts=100"]


# -- the per-agent PER sampler against TorchRL's -------------------------------------------------
def _torchrl_sampler(priority: torch.Tensor, alpha: float, beta: float, eps: float):
    n = len(priority)
    storage = LazyTensorStorage(n)
    storage.set(torch.arange(n), TensorDict({"x": torch.zeros(n)}, [n]))
    sampler = PrioritizedSampler(n, alpha, beta, eps)
    sampler.update_priority(torch.arange(n), priority)
    return sampler, storage


def test_batched_sampler_draws_like_torchrls_prioritized_sampler():
    # 12 agents with their own priorities (a wide spread: 1e-3 .. 3, so uniform or un-powered
    # sampling would be far off). Each agent's empirical distribution over 40 000 draws must be
    # within total-variation 0.03 of the exact p^alpha / sum (expected TV ~0.01 at this n and
    # 120 entries), as must TorchRL's own sampler with the same priorities; the importance weights
    # of the same entries must agree.
    alpha, beta, eps, n, draws, k = 0.6, 0.4, 1e-6, 120, 40_000, 12
    gen = torch.Generator().manual_seed(7)
    priority = torch.rand(k, n, generator=gen).pow(4) * 3 + 1e-3
    mine = BatchedPrioritizedSampler(k, capacity=150, alpha=alpha, beta=beta, eps=eps, block=32)
    for slot in range(n):
        mine.extend(slot)
    mine.update_priority(torch.arange(n).expand(k, n), priority)
    index, info = mine.sample_from_uniform(torch.rand(k, draws, generator=gen), n)
    assert index.shape == (k, draws) and int(index.max()) < n
    torch.manual_seed(0)
    for a in range(k):
        exact = (priority[a].double() + eps) ** alpha
        exact = exact / exact.sum()
        uniform_tv = 0.5 * float((exact - 1 / n).abs().sum())
        assert uniform_tv > 0.2  # the check below can tell PER from uniform sampling
        ours = torch.bincount(index[a], minlength=n).double() / draws
        assert 0.5 * float((ours - exact).abs().sum()) < 0.03
        ref, storage = _torchrl_sampler(priority[a], alpha, beta, eps)
        ref_index, ref_info = ref.sample(storage, draws)
        theirs = torch.bincount(ref_index, minlength=n).double() / draws
        assert 0.5 * float((theirs - exact).abs().sum()) < 0.03
        assert 0.5 * float((theirs - ours).abs().sum()) < 0.05
        weight_of = dict(zip(ref_index.tolist(), ref_info["priority_weight"].tolist(), strict=True))
        for i, w in zip(index[a, :500].tolist(), info["priority_weight"][a, :500].tolist(), strict=True):
            if i in weight_of:
                assert w == pytest.approx(weight_of[i], rel=1e-5)


def test_batched_sampler_new_entries_get_the_largest_priority_seen_like_torchrl():
    # TorchRL gives a new entry the largest raw priority ever set (1 before any update); with
    # alpha = 1 the newest entry's sampling share tells which priority it got.
    mine = BatchedPrioritizedSampler(2, capacity=64, alpha=1.0, beta=0.5, eps=0.0, block=8)
    ref = PrioritizedSampler(64, 1.0, 0.5, 0.0)
    for slot in range(10):
        mine.extend(slot)
    ref.update_priority(torch.arange(10), ref.default_priority)
    p = torch.tensor([0.5, 4.0, 0.25, 1.0, 2.0, 0.5, 0.5, 0.5, 0.5, 0.5])
    mine.update_priority(torch.arange(10).expand(2, 10), torch.stack([p, p / 8]))
    ref.update_priority(torch.arange(10), p)
    mine.extend(10)
    ref.update_priority(torch.tensor([10]), ref.default_priority)
    assert float(ref.default_priority) == 4.0
    assert mine.priority[0, 10].item() == 4.0  # agent 0's max; agent 1 keeps its own (1, from before)
    assert mine.priority[1, 10].item() == 1.0


def test_replay_prewriting_the_next_slots_priority_leaves_the_sampler_as_extend_would():
    # GroupReplayBuffer.update_priority also writes the default priority of the slot the next store
    # fills (and that store then skips the sampler): after every store the sampler must hold
    # exactly what the plain sequence (update, then extend at the store) gives; the plain sampler is
    # TorchRL's PrioritizedSampler per agent (tests above). Capacity 12 wraps around; updates raise
    # the largest priority and sometimes hit the slot the next store fills.
    gen = torch.Generator().manual_seed(2)
    replay = GroupReplayBuffer(2, 12, 9, 4, BatchedPrioritizedSampler(2, 12, alpha=0.7, beta=0.4, eps=1e-6, block=4))
    plain = BatchedPrioritizedSampler(2, 12, alpha=0.7, beta=0.4, eps=1e-6, block=4)
    prewritten = 0
    for t in range(40):
        slot = replay.add(torch.rand(2, 9, generator=gen))
        plain.extend(slot)
        mine, theirs = replay.sampler.state_dict(), plain.state_dict()
        for key, value in theirs.items():
            assert torch.equal(mine[key], value), (t, key)
        if t >= 2 and t % 3:
            index = torch.randint(0, min(t + 1, 12), (2, 5), generator=gen)
            if t % 5 == 0:
                index[:, 0] = replay.cursor  # the slot the next store fills was sampled
            priority = torch.rand(2, 5, generator=gen) * (1 + t / 10)
            replay.update_priority(index, priority)
            plain.update_priority(index, priority)
            prewritten += replay.prewritten is not None
    assert prewritten == 25


@pytest.mark.parametrize("prioritized", [False, True])
def test_group_replay_buffer_samples_through_torchrls_path_and_round_trips(prioritized):
    # The stock ReplayBuffer.sample() (TorchRL's locks, sampler.sample(storage, B), storage.get,
    # collate) gives agent k rows of agent k's own memory; state_dict / load_state_dict restore it.
    gens = [torch.Generator().manual_seed(s) for s in (0, 1)]
    sampler = (BatchedPrioritizedSampler(2, 16, alpha=0.6, beta=0.4, generators=gens) if prioritized
               else BatchedUniformSampler(gens))
    replay = GroupReplayBuffer(2, 16, 3, 5, sampler)
    for t in range(10):
        replay.add(torch.tensor([[t, 0.0, 0.0], [t, 1.0, 1.0]]))
    rows = replay.sample()
    assert rows.shape == (2, 5, 3) and (rows[0, :, 1] == 0).all() and (rows[1, :, 1] == 1).all()
    assert int(rows[..., 0].max()) < 10
    again = GroupReplayBuffer(2, 16, 3, 5, type(sampler)(2, 16, alpha=0.6, beta=0.4) if prioritized
                              else BatchedUniformSampler())
    again.load_state_dict(replay.state_dict())
    assert len(again) == 10 and again.cursor == replay.cursor
    assert torch.equal(again.storage.data, replay.storage.data)
    if prioritized:
        assert all(torch.equal(v, again.sampler.state_dict()[k]) for k, v in replay.sampler.state_dict().items())


# -- the stacked network and one update against TorchRL's DQNLoss --------------------------------
@pytest.mark.parametrize("agent", ["dqn", "double_dueling", "dueling"])
def test_stacked_net_is_k_single_networks(agent):
    a = compose_cfg(f"agent={agent}").agent
    nets = []
    for seed in range(3):
        torch.manual_seed(seed)
        nets.append(make_qnet(a, 8))
    stacked = StackedQNet(nets, "relu")
    x = torch.randn(3, 7, 8)
    out = stacked(x)
    for k, net in enumerate(nets):
        assert torch.allclose(out[k], net(x[k]), atol=1e-6)
        copy = make_qnet(a, 8)
        copy.load_state_dict(stacked.state_dict_of(k))  # the checkpoint format loads into make_qnet
        assert torch.allclose(copy(x[k]), net(x[k]), atol=1e-6)
    assert torch.equal(stacked.flat_from([stacked.state_dict_of(k) for k in range(3)]), stacked.flat.detach())


def _jobs(tmp_path: Path, seeds: list[int], *overrides: str, starts: list[str] | None = None) -> list[Job]:
    jobs = []
    for i, seed in enumerate(seeds):
        extra = [f"terrain.start={starts[i]}"] if starts else []
        cfg = compose_cfg(*TINY, f"seed={seed}", *FRAMES, *extra, *overrides)
        jobs.append(Job(cfg, tmp_path / f"job{i}", f"seed={seed}", prepare(cfg)))
    return jobs


def _store_random_transitions(ln: Learners, rovers: Rovers, n: int, gen: torch.Generator) -> tuple:
    """Store ``n`` random transitions per agent (cells of the 6 × 6 tiny map, any action); returns
    the last one's ``(next cells, rewards, terminated, slot)``."""
    k = len(rovers.offset)
    for _ in range(n):
        state = torch.randint(0, 36, (k,), generator=gen) + rovers.offset
        action = torch.randint(0, 4, (k,), generator=gen)
        nxt = rovers.next_state[state, action]
        reward, term = rovers.reward[state, action], rovers.terminal[state, action]
        slot, _, _, _ = ln.store((state * 4 + action)[:, None], action[:, None])
    return nxt, reward, term, slot


def _set_target(loss_fn, state: dict) -> None:
    """Put a plain network's ``state_dict`` into TorchRL's ``DQNLoss`` target parameters (their keys
    carry the actor's module path in front of the network's)."""
    params = loss_fn.target_value_network_params
    for key in params.keys(True, True):
        name = ".".join(key) if isinstance(key, tuple) else key
        hits = [k for k in state if name.endswith("." + k)]
        assert len(hits) == 1, name
        params.get(key).data.copy_(state[hits[0]])


# Every network shape, head, activation, loss, reduction and optimiser the engine accepts, against
# TorchRL's own DQNLoss (TD0, autograd) and the torch optimiser on each agent's own network.
UPDATE_VARIANTS = [
    ("replay=prioritized",),
    ("replay=uniform",),
    ("agent=dqn", "replay=uniform"),
    ("agent=double", "replay=prioritized"),
    ("agent=dueling", "replay=uniform", "agent.loss_reduction=sum"),
    ("agent.dueling_form=paper", "replay=prioritized"),
    ("agent.activation=tanh", "agent.hidden=[7,5,6]", "replay=prioritized", "agent.loss_reduction=sum"),
    ("agent=dqn", "agent.activation=elu", "agent.optimizer=adam", "replay=prioritized"),
    ("agent.layers_per_levels=1", "replay=uniform"),
    ("agent.loss=smooth_l1", "replay=prioritized"),
    ("agent=double", "agent.loss=smooth_l1", "agent.optimizer=sgd", "replay=uniform"),
]


@pytest.mark.parametrize("overrides", UPDATE_VARIANTS, ids=lambda o: ",".join(o))
def test_one_update_is_torchrls_dqnloss_and_the_optimiser_per_agent(tmp_path, overrides):
    # Fill three agents' memories with random transitions and take three learning steps with the
    # target copy far away, so the target net differs from the online one (where Double and plain
    # DQN would agree) and the optimiser has state. Then one more step of the engine, redone per
    # agent with TorchRL's DQNLoss (TD0, autograd) and the torch optimiser (its state loaded from
    # the engine's slice for that agent) on the agent's own network: same loss, same new weights,
    # same priorities.
    jobs = _jobs(tmp_path, [0, 1, 2], *overrides, "agent.target_update_interval=1000")
    rovers = Rovers(jobs)
    ln = Learners(jobs, rovers)
    assert type(ln.loss).__mro__[1] is DQNLoss and isinstance(ln.updater, HardUpdate)
    assert list(ln.optim.param_groups[0]["params"]) == [ln.net.flat]  # torch.optim over the loss's parameters
    gen = torch.Generator().manual_seed(3)
    _store_random_transitions(ln, rovers, 300, gen)
    if ln.replay.prioritized:  # non-uniform priorities, so the importance weights matter
        ln.replay.sampler.update_priority(torch.arange(300).expand(3, 300), torch.rand(3, 300, generator=gen))
    for _ in range(3):
        ln.learn(torch.rand(3, ln.batch_size, generator=gen), None)
    uniform = torch.rand(3, ln.batch_size, generator=gen)
    index, rows, weight = ln.replay.sample_from(uniform)
    batch = ln.fields.view(rows)
    before = [ln.net.state_dict_of(k) for k in range(3)]
    targets = [ln.net.state_dict_of(k, ln.loss.target.flat) for k in range(3)]
    optim_states = [ln.optimizer_state_of(k) for k in range(3)]
    assert not torch.equal(ln.loss.target.flat, ln.net.flat.detach())
    loss_before = ln.loss_sum.clone()
    ln.learn(uniform, None)
    a = jobs[0].cfg.agent
    levels = count_height_levels(jobs[0].inputs.terrain.levels)
    for k in range(3):
        qnet = make_qnet(a, 8, height_levels=levels)
        qnet.load_state_dict(before[k])
        actor = make_actor(qnet, make_env(jobs[k].cfg.env, jobs[k].inputs.terrain).action_spec_unbatched)
        loss_fn, _ = make_loss(a, actor)  # TorchRL's DQNLoss itself
        assert type(loss_fn) is DQNLoss
        _set_target(loss_fn, targets[k])
        optim = make_optimizer(a, loss_fn)
        optim.load_state_dict(optim_states[k])
        ended = batch["discount"][k][:, None] == 0  # stored as γ (1 - terminated), γ = 0.9
        td = TensorDict({
            "observation": batch["obs"][k], "action": batch["action"][k],
            "next": {"observation": batch["next_obs"][k], "reward": batch["reward"][k][:, None],
                     "terminated": ended, "done": ended},
        }, [ln.batch_size])
        if weight is not None:
            td.set("priority_weight", weight[k])
        loss = loss_fn(td)["loss"]
        assert float(loss.detach()) == pytest.approx(float(ln.loss_sum[k] - loss_before[k]), rel=1e-5)
        optim.zero_grad()
        loss.backward()
        optim.step()
        for key, value in qnet.state_dict().items():
            assert torch.allclose(value, ln.net.state_dict_of(k)[key], atol=1e-6), key
        if ln.replay.prioritized:
            stored = ln.replay.sampler.priority[k, index[k]].float()
            expected = (td.get("td_error").squeeze(-1).sqrt() + ln.replay.sampler.eps).pow(ln.replay.sampler.alpha)
            assert torch.allclose(stored, expected.float(), rtol=1e-4)


def test_an_agents_parameters_do_not_depend_on_another_agents_data(tmp_path):
    # No leakage through the loss, the optimiser or the sampler: three agents take the same ten
    # updates twice, the second time with agent 1's memory filled with other transitions; agents 0
    # and 2 end bit-identical, agent 1 does not.
    def run(fill_seed: int) -> Learners:
        jobs = _jobs(tmp_path, [0, 1, 2])
        rovers = Rovers(jobs)
        ln = Learners(jobs, rovers)
        gens = [torch.Generator().manual_seed(s) for s in (10, fill_seed, 12)]
        for _ in range(200):
            state = torch.stack([torch.randint(0, 36, (1,), generator=g) for g in gens]).squeeze(1) + rovers.offset
            action = torch.stack([torch.randint(0, 4, (1,), generator=g) for g in gens]).squeeze(1)
            ln.store((state * 4 + action)[:, None], action[:, None])
        draws = torch.Generator().manual_seed(0)
        for _ in range(10):
            ln.learn(torch.rand(3, ln.batch_size, generator=draws), None)
        return ln
    a, b = run(11), run(99)
    for k in (0, 2):
        assert torch.equal(a.net.state_dict_of(k)["features.0.weight"], b.net.state_dict_of(k)["features.0.weight"])
        assert all(torch.equal(x, y) for x, y in zip(a.net.state_dict_of(k).values(), b.net.state_dict_of(k).values(),
                                                      strict=True))
        assert torch.equal(a.replay.sampler.priority[k], b.replay.sampler.priority[k])
    assert not torch.equal(a.net.state_dict_of(1)["features.0.weight"], b.net.state_dict_of(1)["features.0.weight"])


@pytest.mark.parametrize("overrides", [("agent=double_dueling",), ("agent=dqn", "replay=uniform")], ids=str)
def test_the_collected_frame_riding_along_gets_its_td_target_under_the_pre_update_networks(tmp_path, overrides):
    # learn(uniform, slot) returns the just-stored transition's TD target (the accumulated Qtarget)
    # from the minibatch's target pass: it must equal td_target() of that transition before the update
    jobs = _jobs(tmp_path, [0, 1], *overrides)
    rovers = Rovers(jobs)
    ln = Learners(jobs, rovers)
    gen = torch.Generator().manual_seed(5)
    nxt, reward, term, slot = _store_random_transitions(ln, rovers, 200, gen)
    discount = ln.gamma * (~term[:, None]).float()
    expected = ln.td_target(reward[:, None], rovers.obs[nxt].unsqueeze(1), discount).squeeze(1)
    before = ln.net.flat.detach().clone()
    y = ln.learn(torch.rand(2, ln.batch_size, generator=gen), slot)
    assert not torch.equal(ln.net.flat.detach(), before)  # an update happened
    assert torch.allclose(y, expected, atol=1e-6)
    assert ln.learn(torch.rand(2, ln.batch_size, generator=gen), None) is None


def test_a_groups_progress_bar_counts_every_agents_frames(tmp_path, capfd):
    # progress=true: one bar for the group, in frames of all its agents (3 agents x 2000 frames;
    # the bar moves every 1000 frames)
    train_group(_jobs(tmp_path, [0, 1, 2], "progress=true", "collector.total_frames=2000", "eval.every_frames=2000"))
    err = capfd.readouterr().err
    assert "6000/6000" in err and "/2000 " not in err, err[-500:]


def test_an_episodes_accumulated_qtarget_sums_its_frames_td_targets_before_their_updates(tmp_path, monkeypatch):
    # The paper's agent (one rover, one frame per batch): episodes.csv's qtarget of an episode is the
    # sum over its frames of each frame's TD target under the networks as that frame was collected,
    # i.e. before the frame's update and before a target copy made by it (every 20th update here).
    # Reference: td_target() of each stored transition, taken as it is stored.
    from hopper_rl.train.engine import train

    seen: list[float] = []
    store = Learners.store

    def recording_store(self, moves, action):
        out = store(self, moves, action)
        with torch.no_grad():
            seen.append(float(self.td_target(out[1], out[2], out[3])[0, 0]))
        return out

    monkeypatch.setattr(Learners, "store", recording_store)
    cfg = compose_cfg(*TINY, "agent=double_dueling", "collector.total_frames=400", "agent.learning_starts=40",
                      "agent.target_update_interval=20", "eval.every_frames=400", "env.max_steps=30")
    train(cfg, tmp_path)
    with (tmp_path / "episodes.csv").open(newline="") as f:
        episodes = [(int(r["frames"]), float(r["qtarget"])) for r in csv.DictReader(f)]
    assert len(episodes) >= 10 and len(seen) == 400
    start = 0
    for end, qtarget in episodes:
        assert qtarget == pytest.approx(sum(seen[start:end]), rel=1e-5, abs=1e-6), (start, end)
        start = end


@pytest.mark.parametrize("slip", [0.0, 0.5])
def test_a_stored_frame_is_the_torchrl_environments_transition(tmp_path, slip):
    # Learners.store looks every move's replay row up in a table built once: each stored field must
    # be what the TorchRL environment gives for that cell and executed action (observation, reward,
    # next observation, γ (1 - terminated)), with the action the agent chose.
    jobs = _jobs(tmp_path, [0, 1], f"env.slip={slip}")
    rovers = Rovers(jobs)
    ln = Learners(jobs, rovers)
    envs = [make_env(OmegaConf.merge(j.cfg.env, {"slip": 0.0}), j.inputs.terrain) for j in jobs]  # the reference
    gen = torch.Generator().manual_seed(4)
    slipped = 0
    for _ in range(40):
        chosen = torch.randint(0, 4, (2, 1), generator=gen)  # [K agents, N = 1 rover]
        before = rovers.state.clone()
        nxt, reward, term, _, _, moves = rovers.step(chosen, torch.rand(2, 1, 2, generator=gen))
        executed = moves - before * 4
        slipped += int((executed != chosen).sum())
        slot, _, next_obs, discount = ln.store(moves, chosen)
        before, chosen, executed, nxt, term = before[:, 0], chosen[:, 0], executed[:, 0], nxt[:, 0], term[:, 0]
        next_obs, discount = next_obs[:, 0], discount[:, 0]
        row = ln.fields.view(ln.replay.storage.data[:, slot])
        for k, env in enumerate(envs):
            local = before[k: k + 1] - rovers.offset[k]
            env.reset(restore={"state": local, "steps": torch.zeros(1, dtype=torch.int64)})
            out = env.step(TensorDict({"action": executed[k: k + 1]}, [1]))["next"]
            assert torch.equal(row["obs"][k], env.observations[int(local)])
            assert int(row["action"][k]) == int(chosen[k])
            assert float(row["reward"][k]) == float(out["reward"])
            assert torch.equal(row["next_obs"][k], out["observation"][0])
            assert torch.equal(next_obs[k], row["next_obs"][k])
            next_local = env.terrain.index(tuple(out["cell"][0].tolist()))
            assert int(nxt[k]) == next_local + int(rovers.offset[k])
            gamma = 0.0 if bool(out["terminated"]) else 0.9
            assert float(row["discount"][k]) == float(discount[k]) == pytest.approx(gamma)
            assert bool(term[k]) == bool(out["terminated"])
        rovers.state = torch.where(term, rovers.start[:, 0], nxt)[:, None]
    assert (slipped > 0) == (slip > 0)  # with slip, executed moves did differ from the chosen ones


@pytest.mark.parametrize("agent", ["agent=double_dueling", "agent=dqn"])
def test_td_targets_come_from_the_target_network_of_the_time(tmp_path, agent):
    # Across several hard updates (TorchRL's HardUpdate, every 2 learning steps), every TD target
    # must equal r + γ (1 - terminated) Q_target(s', a*) through each agent's own TorchRL network
    # with the target's weights of the time (a* from the online network for Double DQN, from the
    # target's for DQN -- which one is read from the config, never from the engine).
    jobs = _jobs(tmp_path, [0, 1], agent, "agent.target_update_interval=2")
    rovers = Rovers(jobs)
    ln = Learners(jobs, rovers)
    gen = torch.Generator().manual_seed(6)
    _store_random_transitions(ln, rovers, 100, gen)
    levels = count_height_levels(jobs[0].inputs.terrain.levels)
    targets_seen = []
    for _ in range(6):
        cells = torch.randint(0, 36, (2, 5), generator=gen) + rovers.offset[:, None]
        reward, discount = torch.rand(2, 5, generator=gen), (torch.rand(2, 5, generator=gen) > 0.3) * 0.9
        y = ln.td_target(reward, rovers.obs[cells], discount)
        for k in range(2):
            online, target = (make_qnet(jobs[k].cfg.agent, 8, height_levels=levels) for _ in range(2))
            online.load_state_dict(ln.net.state_dict_of(k))
            target.load_state_dict(ln.net.state_dict_of(k, ln.loss.target.flat))
            with torch.no_grad():
                q_t = target(rovers.obs[cells[k]])
                chooser = online(rovers.obs[cells[k]]) if bool(jobs[k].cfg.agent.double) else q_t
            best = q_t.gather(-1, chooser.argmax(-1, keepdim=True)).squeeze(-1)
            assert torch.allclose(y[k], reward[k] + discount[k] * best, atol=1e-5)
        targets_seen.append(ln.loss.target.flat.detach().clone())
        ln.learn(torch.rand(2, ln.batch_size, generator=gen), None)
    assert len({tuple(t.tolist()) for t in targets_seen}) == 3  # three target networks were checked


# -- determinism, independence, K-invariance ------------------------------------------------------
def _results(jobs: list[Job]) -> dict[int, tuple[dict, list[dict], list[dict]]]:
    out = {}
    for job in jobs:
        assert job_status(job) is None  # to be trained: fresh, or continued from job.resume
    for job, summary in zip(jobs, train_group(jobs), strict=True):
        s = {k: v for k, v in summary.items() if k not in TIMING}
        if s["first_success"]:
            s["first_success"] = {k: v for k, v in s["first_success"].items() if k != "seconds"}
        assert s == {k: v for k, v in json.loads((job.run_dir / "summary.json").read_text()).items()
                     if k not in TIMING} | {"first_success": s["first_success"]}
        rows = {}
        for name in ("episodes", "evals"):
            with (job.run_dir / f"{name}.csv").open() as f:
                rows[name] = [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(f)]
        out[int(job.cfg.seed)] = (s, rows["episodes"], rows["evals"])
    return out


def test_same_sweep_twice_gives_the_same_results(tmp_path):
    first = _results(_jobs(tmp_path / "a", [0, 1, 2]))
    second = _results(_jobs(tmp_path / "b", [0, 1, 2]))
    assert first == second
    assert first[0][0]["episodes"] > 20 and first[0][0]["updates"] == 1401
    assert first[0][1] != first[1][1]  # the seeds do differ


def test_an_agent_does_not_depend_on_its_companions_at_a_fixed_group_shape(tmp_path):
    # The reproducibility contract (README, "Reproducibility"): at a fixed group shape (the same
    # number of agents, the same settings), changing another agent's seed or its start cell leaves
    # an agent's episodes, evaluations and summary bit-identical -- nothing leaks between agents.
    # Across group *sizes* only equality in distribution is promised (batched kernels may sum in
    # another order when the batch count changes, on some CPUs): see the slow test below.
    three = _results(_jobs(tmp_path / "b", [0, 1, 2]))
    other = _results(_jobs(tmp_path / "c", [7, 1, 2], starts=["[5,5]", "[0,5]", "[0,5]"]))
    assert three[1] == other[1]
    assert three[2] == other[2]
    assert three[0] != other[7]
    assert three[1][1] and three[1][2]


@pytest.mark.slow
def test_alone_and_in_a_group_agents_learn_the_same_in_distribution(tmp_path):
    # Across group sizes the contract is equality in distribution, not in bits: 12 seeds trained
    # one by one (K = 1) and the same 12 seeds as one group (K = 12). Episodes finished and the
    # frame of the first success must not differ detectably (two-sided Mann-Whitney, alpha = 0.01:
    # a correct engine fails this 1 % of the time, a leaking or size-dependent one far more often).
    seeds = list(range(12))
    alone = {}
    for s in seeds:
        alone.update(_results(_jobs(tmp_path / f"alone{s}", [s])))
    group = _results(_jobs(tmp_path / "group", seeds))
    for read in (lambda r: r[0]["episodes"], lambda r: (r[0]["first_success"] or {"frames": 10**9})["frames"]):
        a, g = [read(alone[s]) for s in seeds], [read(group[s]) for s in seeds]
        assert mann_whitney_p(a, g) > 0.01, (a, g)


def test_the_two_sample_tests_against_known_values():
    # Mann-Whitney: clearly shifted samples of 12 give p < 0.01, equal ones p = 1; 1..5 against
    # 6..10 (no ties): the normal approximation with continuity correction gives p = 0.0122.
    # Fisher: 1/10 against 9/10 is p = 0.0011 (two-sided), 5/10 against 5/10 is 1.
    assert mann_whitney_p(list(range(12)), [v + 20 for v in range(12)]) < 0.01
    assert mann_whitney_p(list(range(12)), list(range(12))) > 0.9
    assert mann_whitney_p([1, 2, 3, 4, 5], [6, 7, 8, 9, 10]) == pytest.approx(0.0122, abs=2e-4)
    assert fisher_exact_p(1, 10, 9, 10) == pytest.approx(0.0011, abs=1e-4)
    assert fisher_exact_p(5, 10, 5, 10) == pytest.approx(1.0)


# -- the launcher, end to end ------------------------------------------------------------------------
def test_cli_sweep_writes_per_job_runs_that_analysis_evaluate_and_resume_accept(tmp_path):
    d = tmp_path / "sweep"
    # two worker processes: the three jobs are cut into groups of 2 and 1 (results do not change)
    args = ["-m", *TINY, "seed=0,1,2", "hydra/launcher=vectorized", "hydra.launcher.processes=2", *FRAMES,
            "progress=false", f"hydra.sweep.dir={d}"]
    r = run_module("hopper_rl.run", *args)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "group 1/2: 2 agents (jobs 0, 1)" in r.stderr and "group 2/2: 1 agents (jobs 2)" in r.stderr
    for i in range(3):
        job = d / str(i)
        for name in ("summary.json", "episodes.csv", "evals.csv", "checkpoint.pt", "recording.rrd",
                     ".hydra/config.yaml", ".hydra/overrides.yaml"):
            assert (job / name).exists(), (job, name)
        assert json.loads((job / "summary.json").read_text())["seed"] == i
    # the same jobs in-process, in the same groups (2 + 1 agents): same summaries (timings aside);
    # bit-identity holds for the same group composition only (README, "Reproducibility")
    direct = _results(_jobs(tmp_path / "direct", [0, 1])) | _results(_jobs(tmp_path / "direct2", [2]))
    for i in range(3):
        s = json.loads((d / str(i) / "summary.json").read_text())
        assert {k: v for k, v in s.items() if k not in (*TIMING, "run_name", "first_success")} == \
            {k: v for k, v in direct[i][0].items() if k not in ("run_name", "first_success")}
    from analysis.load import collect
    found = collect(d)
    assert sorted(run.seed for run in found.runs) == [0, 1, 2] and not found.problems
    e = run_module("hopper_rl.evaluate", f"checkpoint={d / '1' / 'checkpoint.pt'}")
    assert e.returncode == 0, e.stderr[-2000:]
    assert json.loads(e.stdout)["greedy"] == json.loads((d / "1" / "summary.json").read_text())["greedy"]
    # resume: finished jobs are not trained again (their files are left as they were)
    before = {i: (d / str(i) / "summary.json").read_text() for i in range(3)}
    again = run_module("hopper_rl.run", *args, "resume=true")
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stderr.count("not trained again") == 3
    assert {i: (d / str(i) / "summary.json").read_text() for i in range(3)} == before


def test_cli_bad_jobs_fail_alone_with_one_line_and_exit_2(tmp_path):
    # start [0,2] is walled in (unreachable goal): that job writes failed.json, the other trains
    d = tmp_path / "sweep"
    r = run_module("hopper_rl.run", "-m", *TINY, "terrain.start=[0,5],[0,2]", "hydra/launcher=vectorized",
                   *FRAMES, "collector.total_frames=300", "progress=false", "record.mode=off",
                   f"hydra.sweep.dir={d}")
    assert r.returncode == 2, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    assert "unreachable" in json.loads((d / "1" / "failed.json").read_text())["error"]
    assert (d / "0" / "summary.json").exists() and not (d / "1" / "summary.json").exists()
    assert r.stderr.strip().splitlines()[-1].startswith("error: 1 sweep job(s) failed")
    # a setting the engine does not run: every job of the group fails with one line naming it
    u = run_module("hopper_rl.run", "-m", *TINY, "seed=0,1", "replay.torchrl.sampler.alpha=0.1",
                   "hydra/launcher=vectorized", "progress=false", "record.mode=serve",
                   f"hydra.sweep.dir={tmp_path / 'fast'}")
    assert u.returncode == 2 and "Traceback" not in u.stderr, u.stderr[-3000:]
    error = json.loads((tmp_path / "fast" / "0" / "failed.json").read_text())["error"]
    assert "replay.torchrl set by hand" in error and "does not support record.mode=serve" in error
    assert np.array([(tmp_path / "fast" / str(i) / "failed.json").exists() for i in range(2)]).all()


def test_the_launcher_plugin_is_found_outside_the_source_checkout(tmp_path):
    # from another directory the repository is not on sys.path: Hydra must find the plugin through
    # the installed package (pyproject's packages.find includes the hydra_plugins namespace)
    import subprocess
    import sys
    code = ("from hydra.core.plugins import Plugins; from hydra.plugins.launcher import Launcher; "
            "print(sorted(p.__name__ for p in Plugins.instance().discover(Launcher)))")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "VectorizedLauncher" in r.stdout


@pytest.mark.parametrize("override", ["record.mode=spawn", "replay.torchrl.sampler.alpha=0.1",
                                      "replay.samplers.independent=x.Y"])
def test_settings_the_engine_does_not_run_are_refused_not_ignored(override):
    from hopper_rl.errors import HopperError
    from hopper_rl.train.engine import check_supported

    check_supported(compose_cfg("record.mode=save"))  # the paper's agent, recorded, runs
    for fine in (("replay=uniform", "agent.lr=0.01"), ("agent=dqn", "replay.alpha=0.3", "agent.optimizer=adam"),
                 ("agent=tabular",), ("env.num_envs=2", "collector.steps_per_batch=3"),
                 ("eval.stop_rule=fixed_point", "eval.value_tol=0.01", "eval.max_steps=0"),
                 ("eval.stop_when_stable=3",)):
        check_supported(compose_cfg(*fine))  # the keys the TorchRL nodes derive from may change
    with pytest.raises(HopperError, match="hydra/launcher=vectorized does not support"):
        check_supported(compose_cfg(override))
    if override == "record.mode=spawn":  # one agent: one live viewer is what a single run wants
        check_supported(compose_cfg(override), agents=1)
    else:  # a hand-set node is refused for one agent too, in a single run's own words
        with pytest.raises(HopperError, match=r"^the training engine does not support [^;]+$"):
            check_supported(compose_cfg(override), agents=1)


def test_a_group_refuses_a_network_it_cannot_stack():
    from hopper_rl.errors import HopperError

    with pytest.raises(HopperError, match="^a group trains MLP and dueling Q networks, not Conv1d$"):
        StackedQNet([torch.nn.Conv1d(1, 4, 3)], "relu")


def test_the_learners_torchrl_nodes_set_by_hand_are_what_the_engine_builds(tmp_path):
    # The loss, target updater and optimiser come from agent.torchrl's TorchRL nodes: a node field
    # set by hand reaches the part (it is neither refused nor ignored).
    from hopper_rl.train.engine import check_supported

    overrides = ("+agent.torchrl.optimizer.rmsprop.weight_decay=0.01", "agent.torchrl.optimizer.rmsprop.lr=0.5",
                 "agent.torchrl.target_net_updater.value_network_update_interval=7")
    check_supported(compose_cfg(*overrides))
    jobs = _jobs(tmp_path, [0], *overrides)
    ln = Learners(jobs, Rovers(jobs))
    group = ln.optim.param_groups[0]
    assert (group["weight_decay"], group["lr"]) == (0.01, 0.5)
    assert ln.updater.value_network_update_interval == 7


def test_agents_with_different_network_shapes_cannot_share_a_group():
    # agent.layers_per_levels gives maps that span different numbers of height levels nets of
    # different depths: one group cannot stack them, and says so in one line
    from hopper_rl.errors import HopperError

    a = compose_cfg("agent=double_dueling", "agent.layers_per_levels=2").agent
    shallow, deep = make_qnet(a, 8, height_levels=2), make_qnet(a, 8, height_levels=6)
    StackedQNet([shallow, make_qnet(a, 8, height_levels=1)], "relu")  # 1 and 2 levels: one layer each
    with pytest.raises(HopperError, match="same network shape"):
        StackedQNet([shallow, deep], "relu")


# -- checkpoints and resume of a whole group ----------------------------------------------------
def _strip(rows: dict) -> dict:
    return {seed: ({k: v for k, v in s.items() if k not in ("run_name", "first_success", "resumes")}, e, v)
            for seed, (s, e, v) in rows.items()}


def test_an_interrupted_group_resumes_to_the_uninterrupted_groups_results(tmp_path):
    # Three agents in one group (the CLI, one process), SIGTERM at a random moment of training:
    # exit 143, a resumable checkpoint per job at the frame it stopped; resume=true trains only the
    # frames left (the bar starts there) and ends with the uninterrupted group's episodes,
    # evaluations and summaries, bit for bit (the same group: README, "Reproducibility").
    import random
    import signal
    import subprocess
    import sys
    import time

    frames = ["collector.total_frames=4000", "eval.every_frames=500", "agent.learning_starts=100"]
    d = tmp_path / "sweep"
    args = ["-m", *TINY, "seed=0,1,2", "hydra/launcher=vectorized", *frames, "progress=false",
            "record.mode=save", f"hydra.sweep.dir={d}"]
    proc = subprocess.Popen([sys.executable, "-m", "hopper_rl.run", *args], cwd=Path(__file__).parents[1],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while not (d / "2" / "episodes.csv").exists() or (d / "2" / "episodes.csv").stat().st_size < 200:
        assert proc.poll() is None and time.time() < deadline, proc.communicate()[1][-3000:]
        time.sleep(0.05)
    time.sleep(random.uniform(0.0, 1.5))
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 143 and "Traceback" not in err, err[-3000:]
    stopped = [torch.load(d / str(i) / "checkpoint.pt", weights_only=True) for i in range(3)]
    assert {c["status"] for c in stopped} == {"interrupted"} and len({c["frames"] for c in stopped}) == 1
    assert 0 < stopped[0]["frames"] < 4000 and not (d / "0" / "summary.json").exists()
    again = run_module("hopper_rl.run", *args, "resume=true")
    assert again.returncode == 0, again.stderr[-3000:]
    for i in range(3):
        s = json.loads((d / str(i) / "summary.json").read_text())
        assert s["resumes"] == 1 and s["frames"] == 4000
        assert (d / str(i) / "recording.resume1.rrd").exists()
    jobs = _jobs(tmp_path / "whole", [0, 1, 2], *frames[:1])
    whole = _results(jobs)
    resumed = {}
    for i in range(3):
        job = Job(jobs[i].cfg, d / str(i), f"seed={i}", jobs[i].inputs)
        s = json.loads((job.run_dir / "summary.json").read_text())
        s = {k: v for k, v in s.items() if k not in TIMING}
        rows = {}
        for name in ("episodes", "evals"):
            with (job.run_dir / f"{name}.csv").open() as f:
                rows[name] = [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(f)]
        resumed[i] = (s, rows["episodes"], rows["evals"])
    assert _strip(resumed) == _strip(whole)
    assert [r[0]["first_success"]["frames"] if r[0]["first_success"] else None for r in resumed.values()] == \
        [r[0]["first_success"]["frames"] if r[0]["first_success"] else None for r in whole.values()]


@pytest.mark.parametrize("schedule", [(), ("agent.lr_end=0.0001", "agent.lr_anneal_steps=800"),
                                      ("agent.target_tau=0.05", "agent.target_update_interval=3")],
                         ids=["constant-lr", "lr-schedule", "soft-target"])
def test_periodic_checkpoints_resume_like_an_interruption(tmp_path, schedule):
    # checkpoint.every_frames: a hard kill after a periodic checkpoint is simulated by resuming from
    # it (the rows logged after it are dropped first); the group ends as the uninterrupted one
    # (agent.lr_end: the resumed group continues the step-size schedule where it stopped;
    # agent.target_tau: the soft updater's count between updates is restored too)
    frames = ("collector.total_frames=1500", "checkpoint.every_frames=700", *schedule)
    whole = _results(_jobs(tmp_path / "a", [0, 1], *frames))
    # train the group once more, keeping a copy of the periodic checkpoint of frame 700
    import shutil

    from hopper_rl.train import engine

    saved = {}
    original = engine._GroupRun.checkpoint

    def keep(self, status, k=None, summary=None):
        original(self, status, k, summary)
        if status == "periodic" and self.frames == 700:
            for j in self.jobs:
                shutil.copy(j.run_dir / "checkpoint.pt", j.run_dir / "periodic.pt")
                saved[j.run_dir] = True
    engine._GroupRun.checkpoint = keep
    jobs = _jobs(tmp_path / "b", [0, 1], *frames)
    try:
        train_group(jobs)
    finally:
        engine._GroupRun.checkpoint = original
    assert len(saved) == 2
    # then the state a kill right after that checkpoint leaves: that checkpoint, no summary, and
    # CSV rows logged after it (they are dropped on resume, since those frames are trained again)
    for j in jobs:
        shutil.copy(j.run_dir / "periodic.pt", j.run_dir / "checkpoint.pt")
        (j.run_dir / "summary.json").unlink()
    resumed = _results(_jobs(tmp_path / "b", [0, 1], *frames, "resume=true"))
    assert _strip(resumed) == _strip(whole)
