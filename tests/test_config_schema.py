"""The typed schemas (hopper_rl/schema.py): every group composes onto its dataclass, so a key it
lacks or a value of the wrong type fails while composing, with Hydra's message on one line and the
closest valid name (hopper_rl/cli.py); --help lists the groups and the most used keys."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import typing

import pytest
from conftest import ROOT
from exp_names import COMMANDS
from helpers import compose_cfg
from hydra.errors import HydraException
from omegaconf import OmegaConf

from hopper_rl import schema
from hopper_rl.cli import closest, one_line
from hopper_rl.errors import HopperError
from hopper_rl.train.inputs import validate

# one typo per group (and per TorchRL node block): the override, and the key Hydra is told to try
TYPOS = {
    "terrain.heigth=3": "terrain.height", "terrain.perturb.percnt=2": "terrain.perturb.percent",
    "env.num_env=2": "env.num_envs", "env.reward.hopp=-1": "env.reward.hop",
    "agent.lrr=0.1": "agent.lr", "agent.torchrl.loss.gama=1": "agent.torchrl.loss.gamma",
    "agent.torchrl.optimizer.rmsprop.lrr=1": "agent.torchrl.optimizer.rmsprop.lr",
    "agent.torchrl.target_net_updater.value_network_update_intervall=3":
        "agent.torchrl.target_net_updater.value_network_update_interval",
    "replay.szie=3": "replay.size", "replay.torchrl.sampler.alpah=1": "replay.torchrl.sampler.alpha",
    "collector.total_frame=5": "collector.total_frames", "eval.every_frame=5": "eval.every_frames",
    "record.mod=off": "record.mode", "checkpoint.every_frame=5": "checkpoint.every_frames",
}
WRONG_TYPES = {  # override -> what OmegaConf says of it
    "terrain.height=tall": "could not be converted to Integer",
    "terrain.perturb.percent=some": "could not be converted to Float",
    "env.num_envs=x": "could not be converted to Integer", "env.slip=lots": "could not be converted to Float",
    "agent.lr=abc": "could not be converted to Float", "agent.double=maybe": "Value 'maybe' is not a valid bool",
    "agent.hidden=[a,b]": "could not be converted to Integer", "replay.size=big": "could not be converted to Integer",
    "collector.total_frames=2.5": "Value '2.5' of type 'float' could not be converted to Integer",
    "eval.every_frames=often": "could not be converted to Integer",
    "record.serve_port=http": "could not be converted to Integer",
    "checkpoint.every_frames=x": "could not be converted to Integer",
}


def _refused(*overrides: str) -> str:
    with pytest.raises(HydraException) as err:
        compose_cfg(*overrides)
    return one_line(err.value)


@pytest.mark.parametrize("override", sorted(TYPOS))
def test_a_mistyped_key_is_refused_naming_the_closest(override):
    message = _refused(override)
    key = override.split("=")[0]
    assert message.startswith(f"Could not override '{key}': Key '{key.rsplit('.', 1)[1]}' not in '")
    assert message.endswith(f"; did you mean {TYPOS[override]}?") and "\n" not in message


def test_the_tabular_agent_is_typed_too():
    assert _refused("agent=tabular", "agent.lrr=1") == (
        "Could not override 'agent.lrr': Key 'lrr' not in 'TabularAgent'; did you mean agent.lr?")
    assert _refused("agent=tabular", "agent.learning_reward.step_cots=1").endswith(
        "did you mean agent.learning_reward.step_cost?")


@pytest.mark.parametrize("override", sorted(WRONG_TYPES))
def test_a_value_of_the_wrong_type_is_refused(override):
    message = _refused(override)
    assert message.startswith(f"Error merging override {override}: ") and WRONG_TYPES[override] in message
    assert "\n" not in message


def test_a_key_added_with_plus_is_still_accepted():
    # Hydra's `+` adds a key the schema does not have (warm starts and TorchRL's optional fields)
    cfg = compose_cfg("+agent.init=pretrained", "+agent.torchrl.optimizer.rmsprop.weight_decay=0.01")
    assert cfg.agent.init == "pretrained" and cfg.agent.torchrl.optimizer.rmsprop.weight_decay == 0.01


def test_the_learning_reward_block_is_checked_against_its_schema():
    # the paper's agents hold null there (typed Any, see DQNAgent): validate merges it onto LearningReward
    with pytest.raises(HopperError, match=r"Key 'move_scal' not in 'LearningReward'; did you mean "
                                          r"agent.learning_reward.move_scale\?"):
        validate(compose_cfg("agent.learning_reward={move_scal:1,step_cost:0,goal:0,hazard:-1}"))
    validate(compose_cfg("agent.learning_reward={move_scale:1,step_cost:0,goal:0,hazard:-1}"))


def _any_fields(cls: type) -> list[str]:
    out = []
    for f in dataclasses.fields(cls):
        inner = schema._schema_of(f.type)
        if inner is not None:
            out += [f"{f.name}.{x}" for x in _any_fields(inner)]
        elif typing.Any in (f.type, *typing.get_args(f.type)) or f.type in (dict, typing.Any):
            out.append(f.name)
    return out


TOPS = [cls for (group, _), cls in schema.SCHEMAS.items() if group == f"{schema.GROUP}/top"]


def test_no_field_swallows_typos_but_the_one_checked_by_validate():
    loose = {f"{cls.__name__}.{name}" for cls in set(schema.SCHEMAS.values()) for name in _any_fields(cls)}
    # the primary configs' group blocks: each is typed by the option chosen (next test), and
    # checkpoint is a path in evaluate and closed_loop; sites.bodies is a value (`all` or a list)
    groups = {f"{cls.__name__}.{g}" for cls in TOPS for g in ("checkpoint", "terrain", "replay", "agent")}
    assert loose == {"DQNAgent.learning_reward", "SitesConfig.sites.bodies"} | groups


@pytest.mark.parametrize("command", COMMANDS[:6] + (("agent=tabular",), ("terrain=body",), ("terrain=file",)))
def test_every_group_composes_onto_its_schema(command):
    cfg = compose_cfg(*command)
    for key in ("env", "collector", "eval", "record", "checkpoint", "terrain", "agent", "replay",
                "agent.torchrl", "replay.torchrl"):
        kind = OmegaConf.get_type(OmegaConf.select(cfg, key))
        assert dataclasses.is_dataclass(kind), (key, kind)


def test_every_schema_is_named_by_a_conf_file():
    text = "\n".join(p.read_text() for p in (ROOT / "conf").rglob("*.yaml"))
    for group, name in schema.SCHEMAS:
        entry = f"{group}@_here_: {name}" if group.endswith("/top") else \
            f"/{group}/{name}@_here_" if "/" in group else f"{group}@{name}: {name}"
        assert entry in text, entry


def test_typed_groups_do_not_collide_with_torchrl_groups():
    # TorchRL's store has groups env, collector, checkpoint: ours live under hopper_schema/ and
    # evaluate's checkpoint=PATH still composes after TorchRL's nodes were read
    from hopper_rl.agents.nodes import torchrl_nodes

    assert torchrl_nodes()["optimizer"]
    cfg = compose_cfg("checkpoint=some/run/checkpoint.pt", config_name="evaluate")
    assert cfg.checkpoint == "some/run/checkpoint.pt"
    assert OmegaConf.get_type(compose_cfg().checkpoint) is schema.Checkpoint


def test_closest_ignores_case_and_word_order():
    assert closest("b", ["A", "B", "body"]) == "B"
    assert closest("dueling_double", ["double", "double_dueling", "dqn", "dueling"]) == "double_dueling"
    assert closest("lrr", ["lr", "loss", "gamma"]) == "lr"
    assert closest("zzz", ["lr", "gamma"]) is None


def _cli(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


@pytest.mark.parametrize("args,line", [
    (("agent.lrr=0.1",), "error: Could not override 'agent.lrr': Key 'lrr' not in 'DQNAgent'; did you mean agent.lr?"),
    (("terrain=b",), "error: terrain=b: no such option (options: A, B, body, discrete, discrete_paper, file, "
                     "generated); did you mean terrain=B?"),
    (("agent=dueling_double",), "error: agent=dueling_double: no such option (options: double, double_dueling, "
                                "dqn, dueling, fast, tabular); did you mean agent=double_dueling?"),
    (("env.num_envs=x",), "error: Error merging override env.num_envs=x: Value 'x' of type 'str' could not be "
                          "converted to Integer"),
    # the top level is typed too (RunConfig): a typo, and a value of the wrong type
    (("sed=1",), "error: Could not override 'sed': Key 'sed' not in 'RunConfig'; did you mean seed?"),
    (("progress=maybe",), "error: Error merging override progress=maybe: Value 'maybe' is not a valid bool (type str)"),
])
def test_the_cli_reports_a_config_error_on_one_line(args, line):
    r = _cli("hopper_rl.plan", *args)
    assert r.returncode == 2 and r.stdout == "" and r.stderr.splitlines() == [line], r.stderr


# each entry point's own top-level keys, typed by its primary config's schema: a typo, a wrong type
OWN_KEYS = [
    ("evaluate", "recordin=x", "Key 'recordin' not in 'EvaluateConfig'; did you mean recording?"),
    ("evaluate", "slip_episodes=many", "Value 'many' of type 'str' could not be converted to Integer"),
    ("closed_loop", "truth.percnt=1", "Key 'percnt' not in 'Truth'; did you mean truth.percent?"),
    ("closed_loop", "episodes=some", "Value 'some' of type 'str' could not be converted to Integer"),
    ("pretrain", "train.stpes=1", "Key 'stpes' not in 'PretrainTrain'; did you mean train.steps?"),
    ("pretrain", "test_sets.mixed.cout=1", "Key 'cout' not in 'PretrainTestSet'; did you mean test_sets.mixed.count?"),
    ("pretrain", "train.reward_jitter=perhaps", "Value 'perhaps' is not a valid bool"),
    ("sites", "sites.lat_stp=1", "Key 'lat_stp' not in 'Sites'; did you mean sites.lat_step?"),
    ("config", "threads=1.5", "Value '1.5' of type 'float' could not be converted to Integer"),
    ("config", "resum=true", "Key 'resum' not in 'RunConfig'; did you mean resume?"),
]


@pytest.mark.parametrize("config_name,override,says", OWN_KEYS)
def test_the_top_level_and_each_entry_points_own_keys_are_typed(config_name, override, says):
    with pytest.raises(HydraException) as err:
        compose_cfg(override, config_name=config_name)
    message = one_line(err.value)
    assert says in message and "\n" not in message, message


ENTRY_POINTS = ("hopper_rl.run", "hopper_rl.plan", "hopper_rl.evaluate", "hopper_rl.closed_loop",
                "hopper_rl.pretrain", "hopper_rl.sites", "hopper_rl.search")


@pytest.mark.parametrize("module", ENTRY_POINTS)
def test_help_lists_the_groups_and_the_most_used_keys(module):
    r = _cli(module, "--help")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert out.startswith(f"python -m {module} [KEY=VALUE ...]")
    for line in ("terrain: A, B, body, discrete, discrete_paper, file",
                 "agent: double, double_dueling, dqn, dueling, fast (deprecated alias of tabular), tabular",
                 "replay: prioritized, uniform", "+exp: body_67P_neck, body_ida", "hydra/launcher: isolated",
                 "agent.lr (float: 0.0025)", "collector.total_frames (int: 30000)", "seed (int: 0)",
                 "--multirun,-m : Run multiple jobs"):
        assert line in out, (line, out)
    assert "hopper_schema" not in out


def test_help_shows_the_values_this_command_line_gives_and_the_entry_points_own_keys():
    out = _cli("hopper_rl.evaluate", "agent=tabular", "--help").stdout
    assert "agent.lr (float: 0.5)" in out and "env.num_envs (int: 256)" in out
    assert "This command's own keys:\ncheckpoint (any: null)\nrecording (str or null: null)" in out
