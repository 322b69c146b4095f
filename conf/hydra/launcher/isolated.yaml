# hydra/launcher=isolated: every job in its own process on this machine (submitit's local
# executor), logs under <sweep dir>/.submitit/. A job that exits or crashes cannot take the others
# down; the tested stand-in for a Slurm cluster (same code path as hydra/launcher=slurm).
#   python -m hopper_rl.run -m hydra/launcher=isolated +exp=perturb4pct seed=0,1,2
defaults:
  - submitit_local

timeout_min: 120          # per job; the faithful agent at 200k frames needs ~17 min on a free core
cpus_per_task: 1
tasks_per_node: 1
