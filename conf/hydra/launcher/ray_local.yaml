# hydra/launcher=ray_local: a local Ray runtime started for the sweep and stopped at its end
# (hydra-ray-launcher 1.2.2 + ray 2.60: the `ray` extra, installed by `make test`).
#   python -m hopper_rl.run -m hydra/launcher=ray_local +exp=perturb1pct,perturb2pct seed=0,1,2
# Tested in tests/test_cluster.py (a 2-job sweep; no Ray process is left behind).
defaults:
  - ray

ray:
  init:
    address: null           # start a local Ray instance
    num_cpus: 2             # this machine's cores
    include_dashboard: false
  remote:
    num_cpus: 1             # one job per core (torch runs one thread per job)
