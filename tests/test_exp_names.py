"""Issue 23's renames keep every name users typed: each ``+exp=`` name (alone and with the old
``agent=fast``), ``+preset=fast`` and the defaults compose to the config they composed to on
``main`` before the renames, and build the same map (``tests/data/exp_names_before.json``, written
by ``tests/exp_names.py`` then). The one change: the tabular agent's ``agent.name`` is ``tabular``
(it was ``fast``), for the new name and the deprecated alias alike."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from exp_names import COMMANDS, FIXTURE, built_map, composed, key
from helpers import compose_cfg

from hopper_rl.config import CONFIG_DIR, deprecated_choices

BEFORE = json.loads(FIXTURE.read_text())
RENAMED_AGENTS = {"fast": "tabular"}  # agent.name: the only value allowed to differ from the snapshot
ROOT = Path(__file__).resolve().parent.parent


# Keys added after the snapshot (issue 22 §2: the DQN tutorial's readings), at the values that keep
# every earlier config's behaviour: a name typed before composes to its old config plus these.
ADDED_DQN = {"weight_init": "torch", "terminal_mask": True, "prefill_frames": 0, "value_sweeps": 0,
             "explore": "uniform", "fourier_octaves": 0,  # fourier_octaves: issue 22 §4's input encoding, off
             "lr_end": None, "lr_anneal_steps": 0,  # issue 22 §4's step-size schedule, off (agent.lr throughout)
             "target_tau": None}  # issue 22 §4's Polyak-averaged target, off (the target copied)
# the tabular agent's sound stop made fast (issue 21): value sweeps over its tried moves and
# exploration aimed at untried ones, new defaults of agent=tabular (its runs change; nothing else's)
ADDED_TABULAR = {"value_sweeps": 10000, "explore": "untried"}
ADDED_PER = {"priority_clip": None, "beta_increment": None, "new_priority": "seen"}


def _expected(command: tuple[str, ...]) -> dict:
    expected = json.loads(json.dumps(BEFORE["configs"][key(command)]))
    agent = expected["agent"]
    agent["name"] = RENAMED_AGENTS.get(agent["name"], agent["name"])
    if "learn_every" in agent:  # the DQN family (the tabular agent has no network to initialise)
        agent.update(ADDED_DQN)
    else:
        agent.update(ADDED_TABULAR)
    if expected["replay"]["kind"] == "prioritized":
        expected["replay"].update(ADDED_PER)
    agent["torchrl"]["soft_target_net_updater"] = {"_target_": "hopper_rl.agents.group.GroupSoftUpdate",
                                                   "tau": agent.get("target_tau")}
    agent["torchrl"]["optimizer"]["rmsprop_tf1"] = {"_target_": "hopper_rl.agents.tf1_rmsprop.TF1RMSprop",
                                                    "lr": agent["lr"], "alpha": 0.9, "eps": 1e-10}
    return expected


def test_the_snapshot_covers_every_name():
    assert set(BEFORE["configs"]) == {key(c) for c in COMMANDS}
    # every +exp name of the release before (plus the new ones, +exp=perturb and +exp=generated) is in the snapshot
    names = {p.stem for p in (Path(CONFIG_DIR) / "exp").glob("*.yaml")} - {"perturb", "generated"}
    assert {f"+exp={n}" for n in names} <= set(BEFORE["configs"])


@pytest.mark.parametrize("command", COMMANDS, ids=key)
def test_a_name_typed_before_composes_to_the_same_config(command):
    assert composed(command) == _expected(command)


def _map_params():
    # body windows need the bodies extra and the fetched models (make test-bodies)
    return [pytest.param(k, marks=pytest.mark.bodies) if "body_" in k else k for k in sorted(BEFORE["maps"])]


@pytest.mark.parametrize("name", _map_params())
def test_a_name_typed_before_builds_the_same_map(name):
    before = BEFORE["maps"][name]
    now = built_map(composed(tuple(name.split()) if name != "(defaults)" else ()))
    assert now["start"] == before["start"] and now["goal"] == before["goal"]
    assert np.array_equal(np.array(now["levels"]), np.array(before["levels"]))


def test_the_alias_composes_to_exactly_the_new_name():
    assert composed(("agent=fast",)) == composed(("agent=tabular",))
    assert composed(("+exp=perturb4pct", "agent=fast")) == composed(("+exp=perturb4pct", "agent=tabular"))
    assert composed(("+preset=fast",)) == composed(("+preset=tabular",))
    # the new name alone is the whole tabular configuration (its rovers, memory, stopping rule)
    cfg = compose_cfg("agent=tabular")
    assert (cfg.agent.table, cfg.env.num_envs, cfg.env.observation, cfg.replay.kind, cfg.eval.stop_rule) == (
        True, 256, "index", "uniform", "fixed_point")


@pytest.mark.parametrize("percent", [1, 2, 3, 4])
def test_one_perturb_file_gives_each_percent_with_the_papers_seed(percent):
    one = composed(("+exp=perturb", f"terrain.perturb.percent={percent}"))
    assert one == composed((f"+exp=perturb{percent}pct",))
    assert one["terrain"]["perturb"] == {"percent": percent, "seed": 2020}


def test_terrainB_at_4_percent_is_not_perturb4pct():
    # the trap of issue 23: the same percent, another perturbation seed, so other cells
    trap = BEFORE["configs"]["+exp=terrainB terrain.perturb.percent=4"]["terrain"]["perturb"]
    assert trap == {"percent": 4, "seed": 0}
    a = BEFORE["maps"]["+exp=perturb4pct"]["levels"]
    b = BEFORE["maps"]["+exp=terrainB terrain.perturb.percent=4"]["levels"]
    assert not np.array_equal(np.array(a), np.array(b))


def test_exp_files_select_rather_than_restate():
    # the paper experiments name a terrain, an agent and a budget; start and goal live in the terrain file
    for path in (Path(CONFIG_DIR) / "exp").glob("*.yaml"):
        data = yaml.safe_load(path.read_text())
        if path.stem.startswith("body_"):  # a window on a body: its site, size and ends are the experiment
            continue
        terrain = data.get("terrain", {})
        assert not {"start", "goal"} & set(terrain), path.name
        assert "collector" not in data, path.name  # the budget is conf/budget/paper.yaml


def test_deprecated_choices_name_the_new_option():
    assert deprecated_choices(["agent=tabular", "terrain=B"]) == []
    [line] = deprecated_choices(["agent=fast", "seed=1"])
    assert line.startswith("warning: agent=fast is deprecated, use agent=tabular")
    assert len(deprecated_choices(["agent=dqn,fast"])) == 1  # a sweep over it
    [line] = deprecated_choices(["+preset=fast"])
    assert "use preset=tabular" in line


def test_the_alias_warns_once_on_stderr_and_plans_the_same():
    def plan(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "hopper_rl.plan", *args], cwd=ROOT, capture_output=True,
                              text=True, check=True)

    old, new = plan("agent=fast"), plan("agent=tabular")
    assert old.stdout == new.stdout and new.stderr == ""
    assert old.stderr.splitlines() == [
        "warning: agent=fast is deprecated, use agent=tabular (the same configuration); the old name goes in "
        "the next release"]
