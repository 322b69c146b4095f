# hydra/launcher=ray_local: a local Ray cluster started for the sweep (hydra-ray-launcher; needs
# `pip install hydra-ray-launcher`, ~60 packages, not in the project's extras).
#   python -m hopper_rl.run -m hydra/launcher=ray_local +exp=perturb1pct,perturb2pct seed=0,1,2
defaults:
  - ray

ray:
  init:
    address: null           # start a local Ray instance
    num_cpus: 2             # this machine's cores
    include_dashboard: false
  remote:
    num_cpus: 1             # one job per core (torch runs one thread per job)
