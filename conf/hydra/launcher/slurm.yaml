# hydra/launcher=slurm: one Slurm array job per sweep (hydra-submitit-launcher). Run here on a
# single-node Slurm cluster started by scripts/slurm_local.sh (a failing job, a pre-empted and
# resumed one; log: benchmarks/results/slurm_run.log); hydra/launcher=isolated runs the same
# submitit code path without Slurm. For your cluster: partition, account, setup (activate the venv).
#   python -m hopper_rl.run -m hydra/launcher=slurm hydra.launcher.partition=cpu \
#       +exp=perturb1pct,perturb2pct,perturb3pct,perturb4pct seed=0,1,2,3,4
defaults:
  - submitit_slurm

timeout_min: 120          # the faithful agent: ~17 min per 200k frames on one core; leave margin
cpus_per_task: 1          # one torch thread per job (config `threads: 1`) is fastest for these nets
mem_gb: 4
nodes: 1
tasks_per_node: 1
array_parallelism: 64     # jobs of the array running at once
partition: null           # set for your cluster: hydra.launcher.partition=...
account: null
setup: []                 # e.g. ["source .venv/bin/activate"]
