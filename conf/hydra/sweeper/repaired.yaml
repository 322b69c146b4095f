# The search for a repaired paper agent (issue 22 §4): Optuna's TPE over the paper's agent family
# (an MLP on a position-only observation, one rover, Double + Dueling + PER as Table 2; no Q table,
# not the planner's map observation), one trial = hopper_rl.search's group of seeds x maps.
#   python -m hopper_rl.search -m hydra/sweeper=repaired [hydra.sweeper.n_trials=N]
# Needs the search extra (hydra-optuna-sweeper 1.3.0, optuna 2.10.1, sqlalchemy<2 for sqlite storage).
defaults:
  - optuna

direction: maximize
study_name: repaired
n_trials: 24
n_jobs: 1                # trials one after another: each is already a group of seeds x maps on one core
storage: null            # sqlite:///search.db to share one study between processes, or to continue it later
# Continuing a study: the same storage and hydra.sweep.dir, and another sampler.seed (the same seed
# draws the first launch's start-up parameters again; hopper_rl.search refuses the repeat).
sampler:
  _target_: optuna.samplers.TPESampler
  seed: 0
  n_startup_trials: 8    # random trials before TPE models the scores
params:
  search.objective: choice(paper, g1, g099_goal1)
  search.width: choice(15, 64, 128)
  agent.lr: tag(log, interval(0.0003, 0.01))
  agent.target_update_interval: choice(100, 300, 1000)
  agent.eps_anneal_steps: choice(3600, 30000, 100000)
  agent.optimizer: choice(rmsprop, adam)
  agent.batch_size: choice(32, 128)
  env.observation: choice(vertices, relative, rectangle)
