"""The replay memory, optimiser, target updater and loss are built from TorchRL's own Hydra nodes.

``conf/`` carries, under ``replay.torchrl`` and ``agent.torchrl``, one node per part with TorchRL's
``_target_`` and values interpolated from our keys; :mod:`hopper_rl.agents.nodes` merges each onto
TorchRL's registered ConfigStore node and instantiates it. These tests fail if a part stopped
coming from its node (a node changed by hand must change the part), if a node stopped being
TorchRL's, or if a setting a node cannot hold were quietly dropped.
"""

from __future__ import annotations

import copy

import hydra
import pytest
import torch
from helpers import compose_cfg
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf, open_dict
from torchrl.data import Categorical, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import PrioritizedSampler, RandomSampler
from torchrl.data.replay_buffers.storages import LazyTensorStorage
from torchrl.objectives import DQNLoss, HardUpdate, SoftUpdate

from hopper_rl.agents import make_actor, make_loss, make_optimizer, make_qnet, make_replay
from hopper_rl.agents.group import GroupDQNLoss, GroupHardUpdate, GroupSoftUpdate, StackedQNet
from hopper_rl.agents.nodes import option_for, registered, torchrl_nodes
from hopper_rl.agents.segment_sampler import SegmentPrioritizedSampler
from hopper_rl.config import ADDED_KEYS
from hopper_rl.errors import HopperError
from hopper_rl.train.checkpoint import config_changes
from hopper_rl.train.inputs import validate

SPEC = Categorical(4)


def _learner(*overrides: str):
    cfg = compose_cfg(*overrides)
    qnet = StackedQNet([make_qnet(cfg.agent, 3)], str(cfg.agent.activation))  # the engine's, K = 1
    loss, updater = make_loss(cfg.agent, make_actor(qnet, SPEC), qnet)
    return cfg, loss, updater, make_optimizer(cfg.agent, loss)


@pytest.mark.parametrize("overrides,options", [
    (["replay=uniform"], {"storage": "lazy_tensor", "sampler": "random", "replay_buffer": "tensordict"}),
    (["replay=prioritized"], {"storage": "lazy_tensor", "sampler": "prioritized", "replay_buffer": "tensordict"}),
])
def test_the_replay_nodes_are_torchrl_configstore_nodes(overrides, options):
    nodes = compose_cfg(*overrides).replay.torchrl
    assert {group: option_for(group, nodes[group]._target_) for group in options} == options
    # the composed config carries TorchRL's own _target_ (the one its registered node builds)
    for group, option in options.items():
        assert nodes[group]._target_ == registered(group, option)._target_


@pytest.mark.parametrize("agent", ["dqn", "double_dueling", "tabular"])
def test_the_agent_nodes_are_torchrl_configstore_nodes(agent):
    nodes = compose_cfg(f"agent={agent}").agent.torchrl
    assert {name: option_for("optimizer", node._target_) for name, node in nodes.optimizer.items()
            if name != "rmsprop_tf1"} == {"rmsprop": "rmsprop", "adam": "adam", "sgd": "sgd"}
    # TF1's RMSProp (ours: TorchRL has no node for it) takes optimizer/rmsprop's fields
    assert set(nodes.optimizer.rmsprop_tf1) - {"_target_"} <= set(registered("optimizer", "rmsprop"))
    # the target updater takes target_net_updater/hard's fields, built by TorchRL's HardUpdate subclass
    assert set(nodes.target_net_updater) - {"_target_"} <= set(registered("target_net_updater", "hard"))
    assert issubclass(hydra.utils.get_class(nodes.target_net_updater._target_), HardUpdate)
    # the loss takes loss/dqn's fields (DQNLossConfig), built by our factory (GroupDQNLoss, or DQNLoss itself)
    assert set(nodes.loss) - {"_target_"} <= set(registered("loss", "dqn"))


def test_the_buffer_is_built_from_the_sampler_and_storage_nodes():
    cfg = compose_cfg("replay=prioritized", "replay.alpha=0.3", "replay.beta=0.5", "replay.size=64")
    assert cfg.replay.torchrl.sampler._target_ == "torchrl.data.replay_buffers.PrioritizedSampler"
    rb = make_replay(cfg.replay, batch_size=8, seed=0)
    assert type(rb) is TensorDictReplayBuffer and type(rb.sampler) is PrioritizedSampler
    assert (rb.sampler.alpha, rb.sampler.beta, rb.sampler.max_size, rb.storage.max_size) == (0.3, 0.5, 64, 64)
    assert type(rb.storage) is LazyTensorStorage and rb.priority_key == "td_error" and rb.batch_size == 8
    # a node changed by hand changes the part: it is built from the node, not from replay.alpha
    cfg.replay.torchrl.sampler.alpha = 0.7
    cfg.replay.torchrl.storage.max_size = 32
    rb = make_replay(cfg.replay, batch_size=8, seed=0)
    assert (rb.sampler.alpha, rb.storage.max_size) == (0.7, 32)
    assert type(make_replay(compose_cfg("replay=uniform").replay, batch_size=8).sampler) is RandomSampler
    seg = make_replay(compose_cfg("replay.sampling=segments", "replay.eps=0.01").replay, batch_size=8, seed=0)
    assert type(seg.sampler) is SegmentPrioritizedSampler and seg.sampler.priority_eps == 0.01


def test_a_node_that_cannot_express_a_setting_is_refused():
    # not a field of TorchRL's PrioritizedSamplerConfig (added with `+`: our schema lists only what conf/ sets)
    cfg = compose_cfg("replay=prioritized", "+replay.torchrl.sampler.temperature=2.0")
    no_field = r"^replay.torchrl.sampler: Key 'temperature' not in 'PrioritizedSamplerConfig'$"
    with pytest.raises(HopperError, match=no_field):
        make_replay(cfg.replay, batch_size=8)
    cfg = compose_cfg("replay=uniform")
    cfg.replay.torchrl.sampler._target_ = "collections.OrderedDict"
    with pytest.raises(HopperError, match=r"^TorchRL's ConfigStore has no 'sampler' node that builds collections"):
        make_replay(cfg.replay, batch_size=8)
    cfg.replay.torchrl.sampler._target_ = "torchrl.data.replay_buffers.PrioritizedSampler"
    with pytest.raises(HopperError, match=r"^replay.torchrl.sampler: could not build torchrl.data.replay_buffers.Prio"):
        make_replay(cfg.replay, batch_size=8)  # TorchRL's node has no alpha or beta of its own
    with open_dict(cfg.replay.torchrl.sampler):  # fields the uniform schema's sampler node does not have
        cfg.replay.torchrl.sampler.update(max_capacity=64, alpha=0.6, beta=0.4)
    with pytest.raises(HopperError, match=r"^replay.kind=uniform but replay.torchrl.sampler builds PrioritizedSampl"):
        make_replay(cfg.replay, batch_size=8)
    cfg = compose_cfg("agent.torchrl.loss.delay_value=false")
    qnet = StackedQNet([make_qnet(cfg.agent, 3)], str(cfg.agent.activation))
    with pytest.raises(HopperError, match=r"^agent.torchrl.loss.delay_value=false: the engine needs a target network$"):
        make_loss(cfg.agent, make_actor(qnet, SPEC), qnet)
    single = make_qnet(cfg.agent, 3)  # a plain network: TorchRL's DQNLoss (no qnet), or stacked
    with pytest.raises(HopperError, match=r"^dqn_loss takes a stacked network .*, not DuelingMlpDQNet$"):
        make_loss(cfg.agent, make_actor(single, SPEC), single)
    with pytest.raises(HopperError, match=r"^agent.optimizer=rmsprop but agent.torchrl.optimizer.rmsprop builds Adam$"):
        _learner("agent.torchrl.optimizer.rmsprop._target_=torch.optim.Adam")


@pytest.mark.parametrize("name,cls,extra", [
    ("rmsprop", torch.optim.RMSprop, {"alpha": 0.99, "eps": 1e-8, "momentum": 0.0, "centered": False}),
    ("adam", torch.optim.Adam, {"eps": 1e-8, "betas": (0.9, 0.999), "amsgrad": False}),  # eps: torch's, not 1e-4
    ("sgd", torch.optim.SGD, {"momentum": 0.0, "nesterov": False}),
])
def test_the_optimiser_is_built_from_its_node(name, cls, extra):
    _, _, _, opt = _learner(f"agent.optimizer={name}", "agent.lr=0.125")
    group = opt.param_groups[0]
    # foreach off: the engine's Q network is one flat tensor, where the single-tensor step is faster
    assert type(opt) is cls and group["lr"] == 0.125 and group["foreach"] is False
    assert {k: group[k] for k in extra} == extra
    _, _, _, opt = _learner(f"agent.optimizer={name}", f"+agent.torchrl.optimizer.{name}.weight_decay=0.5")
    assert opt.param_groups[0]["weight_decay"] == 0.5  # from the node


def test_the_loss_and_target_updater_are_built_from_their_nodes():
    cfg, loss, updater, _ = _learner("agent=double_dueling", "agent.target_update_interval=7", "agent.gamma=0.5",
                                     "agent.loss=smooth_l1", "agent.loss_reduction=sum")
    assert type(loss) is GroupDQNLoss and type(updater) is GroupHardUpdate and isinstance(updater, HardUpdate)
    assert (loss.double_dqn, loss.loss_function, loss.reduction, loss.gamma) == (True, "smooth_l1", "sum", 0.5)
    assert updater.value_network_update_interval == 7
    # without a stacked network, TorchRL's DQNLoss itself from the same node, its TD(0) estimator's γ ours
    single = make_qnet(cfg.agent, 3)
    stock, _ = make_loss(cfg.agent, make_actor(single, SPEC))
    assert type(stock) is DQNLoss and stock.value_estimator.gamma == 0.5 and stock.reduction == "sum"
    _, loss, updater, _ = _learner("agent=dqn", "agent.torchrl.target_net_updater.value_network_update_interval=11",
                                   "agent.torchrl.loss.double_dqn=true")
    assert updater.value_network_update_interval == 11 and loss.double_dqn is True  # from the nodes


def test_target_tau_builds_torchrl_s_soft_update_that_moves_tau_of_the_way_every_interval():
    _, loss, updater, _ = _learner("agent=double_dueling", "agent.target_tau=0.25", "agent.target_update_interval=3")
    assert type(updater) is GroupSoftUpdate and isinstance(updater, SoftUpdate)
    online, target = loss.online.flat, loss.target.flat
    with torch.no_grad():
        online.add_(torch.linspace(-1.0, 2.0, online.numel()).view_as(online))  # online and target now differ
    before = target.detach().clone()
    for _ in range(2):  # calls 1 and 2 of 3: no update
        updater.step()
        assert torch.equal(target, before)
    updater.step()  # call 3: target <- target + tau (online - target)
    torch.testing.assert_close(target, before + 0.25 * (online.detach() - before), rtol=0, atol=1e-6)
    assert not torch.equal(target, online)
    # the node is TorchRL's soft one; a node changed by hand changes the part
    assert option_for("target_net_updater", "torchrl.objectives.utils.SoftUpdate") == "soft"
    _, _, updater, _ = _learner("agent=dqn", "agent.target_tau=0.5", "agent.torchrl.soft_target_net_updater.tau=0.125")
    assert updater.eps == 1 - 0.125
    _, _, updater, _ = _learner("agent=dqn")  # target_tau null: the copy
    assert type(updater) is GroupHardUpdate


def test_inputs_refuse_a_config_without_its_torchrl_nodes():
    def without(key: str) -> DictConfig:  # e.g. a checkpoint's config from before the nodes (untyped)
        cfg = OmegaConf.create(OmegaConf.to_container(compose_cfg()))
        del cfg[key.split(".")[0]][key.split(".")[1]]
        return cfg

    with pytest.raises(HopperError, match=r"^agent.torchrl is missing: the config names no TorchRL nodes"):
        validate(without("agent.torchrl"))
    with pytest.raises(HopperError, match=r"^replay.torchrl is missing"):
        validate(without("replay.torchrl"))
    with pytest.raises(HydraException, match=r"Error merging override ~agent.torchrl"):  # the schema needs it
        compose_cfg("~agent.torchrl")
    with pytest.raises(HopperError, match=r"^replay.torchrl: "):  # an interpolation that cannot resolve
        validate(compose_cfg("replay.torchrl.storage.max_size=${replay.nothing}"))


def test_a_checkpoint_from_before_the_nodes_resumes_and_a_changed_node_does_not():
    def resolved(*overrides: str) -> dict:
        return OmegaConf.to_container(compose_cfg(*overrides), resolve=True)

    current = resolved()
    old = copy.deepcopy(current)  # a checkpoint's config written before the nodes existed
    for group, key in (("agent", "torchrl"), ("replay", "torchrl"), ("replay", "samplers")):
        del old[group][key]
    assert config_changes(old, current) == []
    assert config_changes(old, resolved("agent.lr=0.1")) == ["agent.lr: 0.0025 -> 0.1"]
    # both with nodes: a node changed by hand is a change, like any other setting
    assert config_changes(current, resolved("agent.torchrl.loss.double_dqn=false")) == [
        "agent.torchrl.loss.double_dqn: True -> False"]


@pytest.mark.parametrize("key", sorted(ADDED_KEYS))
def test_a_checkpoint_from_before_a_key_resumes_at_its_old_value_only(key):
    # ADDED_KEYS says what the code did before the key existed: it must still be the default ...
    current = OmegaConf.to_container(compose_cfg(), resolve=True)
    group, name = key.split(".")
    value = current[group][name]
    assert type(value) is type(ADDED_KEYS[key]) and value == ADDED_KEYS[key]
    old = copy.deepcopy(current)  # a checkpoint's config written before the key existed
    del old[group][name]
    assert config_changes(old, current) == []
    # ... and the key set to anything else is a change the resume refuses
    other = copy.deepcopy(current)
    other[group][name] = "changed"
    assert config_changes(old, other) == [f"{key}: '<absent>' -> 'changed'"]


def test_torchrl_s_nodes_stay_out_of_hydra_s_config_store():
    # TorchRL registers groups named like our settings (checkpoint, env, collector): left in the
    # process-wide store they would turn evaluate's checkpoint=PATH into a failing group choice
    from hydra.core.config_store import ConfigStore

    assert set(torchrl_nodes()["sampler"]) >= {"random", "prioritized"}
    assert not {"checkpoint", "collector", "sampler", "trainer"} & set(ConfigStore.instance().repo)
    make_replay(compose_cfg("replay=uniform").replay, batch_size=8)
    assert compose_cfg("checkpoint=pretrained", config_name="evaluate").checkpoint == "pretrained"
    assert compose_cfg("checkpoint.every_frames=5").checkpoint.every_frames == 5
