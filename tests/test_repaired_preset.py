"""+preset=repaired (issue 22 §4) and the candidate it came from: each is the search trial that was run
for it, its objective's exact optimum is the min-energy route on every shipped experiment (the
oracle's check), it stays inside the paper's family, and the engine trains it."""

from __future__ import annotations

import pytest
from helpers import TINY, compose_cfg
from omegaconf import OmegaConf

from hopper_rl.agents.learning import learning_rewards
from hopper_rl.config import PAPER_EXPERIMENTS
from hopper_rl.env import make_rewards
from hopper_rl.oracle import build_model, min_energy_path, path_energy, value_iteration
from hopper_rl.search import OBJECTIVES
from hopper_rl.terrain import make_terrain
from hopper_rl.train.engine import check_supported, train
from hopper_rl.train.inputs import validate

SEVEN = PAPER_EXPERIMENTS
PRESETS = ("repaired", "repaired_candidate")
# the trials experiments/repaired/README.md reports: hopper_rl.search with search.objective=g099x10
# search.width=256 and these overrides, the target period apart
TRIAL = ["agent.fourier_octaves=6", "agent.optimizer=adam", "agent.lr=0.0005", "agent.batch_size=64",
         "env.start_mode=random", "env.max_steps=100", "eval.max_steps=1000", "agent.eps_anneal_steps=30000",
         "agent.lr_end=0.0", "agent.lr_anneal_steps=200000", "replay.size=200000"]
TARGET = {"repaired": 500,  # `t500`, the bar's tables on the seven experiments (sessions 18-20)
          "repaired_candidate": 1000}  # p25, p26 and "The bar, begun" (p14 .. p18 and p20 with g098x10)


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("exp", ["discrete", "terrainB"])
def test_the_preset_is_the_search_trial_that_was_run(exp, preset):
    composed = compose_cfg(f"+exp={exp}", f"+preset={preset}")
    trial = compose_cfg(f"+exp={exp}", *TRIAL, f"agent.target_update_interval={TARGET[preset]}",
                        *OBJECTIVES["g099x10"], "agent.hidden=[256,256]")
    assert OmegaConf.to_container(composed, resolve=True) == OmegaConf.to_container(trial, resolve=True)


@pytest.mark.parametrize("exp", SEVEN)
def test_the_preset_keeps_the_papers_family_and_its_objectives_optimum_is_the_min_energy_route(exp):
    # (the candidate differs from it in the target period only: the test above)
    cfg = compose_cfg(f"+exp={exp}", "+preset=repaired")
    validate(cfg)
    check_supported(cfg)
    paper = compose_cfg(f"+exp={exp}")
    # the family: the experiment's agent and replay, an MLP on the paper's observation, no table, and
    # the scored reward untouched
    assert (cfg.agent.name, cfg.replay.kind, cfg.env.observation) == (paper.agent.name, paper.replay.kind, "vertices")
    assert not cfg.agent.table and cfg.env.reward == paper.env.reward and cfg.env.num_envs == 1
    terrain, rewards = make_terrain(cfg.terrain), make_rewards(cfg.env.reward)
    scored = build_model(terrain, rewards, str(cfg.env.off_map))
    learned = build_model(terrain, learning_rewards(rewards, cfg.agent), str(cfg.env.off_map))
    path = value_iteration(learned, float(cfg.agent.gamma)).path
    assert path is not None and path[0] == tuple(terrain.start) and path[-1] == tuple(terrain.goal)
    assert path_energy(scored, path) == pytest.approx(min_energy_path(scored).energy, abs=1e-9)


def test_the_engine_trains_the_preset(tmp_path):
    cfg = compose_cfg(*TINY, "+preset=repaired", "agent.hidden=[16,16]", "collector.total_frames=300",
                      "agent.learning_starts=50", "eval.every_frames=100")
    s = train(cfg, tmp_path)
    # learning starts at max(learning_starts, batch 64) = 64 stored frames: updates 64..300
    assert s["frames"] == 300 and s["updates"] == 300 - 64 + 1


@pytest.mark.parametrize("objective", [o for o in OBJECTIVES if o != "paper"])
def test_every_search_objective_but_the_papers_has_the_min_energy_route_as_its_exact_optimum(objective):
    # what hopper_rl.search may train the agent on (experiments/repaired/objectives.md): the oracle's
    # value iteration on that learning reward flies the min-energy route on all seven experiments
    for exp in SEVEN:
        cfg = compose_cfg(f"+exp={exp}", *OBJECTIVES[objective])
        terrain, rewards = make_terrain(cfg.terrain), make_rewards(cfg.env.reward)
        scored = build_model(terrain, rewards, str(cfg.env.off_map))
        learned = build_model(terrain, learning_rewards(rewards, cfg.agent), str(cfg.env.off_map))
        path = value_iteration(learned, float(cfg.agent.gamma)).path
        assert path is not None, (objective, exp)
        assert path_energy(scored, path) == pytest.approx(min_energy_path(scored).energy, abs=1e-9), (objective, exp)
