# hydra/launcher=ray_cluster: jobs on an already-running Ray cluster (`ray start --head` on the
# head node, workers joined); run the sweep from a node of that cluster. Needs hydra-ray-launcher.
#   python -m hopper_rl.run -m hydra/launcher=ray_cluster +exp=perturb4pct seed=0,1,2,3,4,5,6,7
defaults:
  - ray

ray:
  init:
    address: auto           # connect to the running cluster
  remote:
    num_cpus: 1
    max_calls: 1            # a fresh worker process per job: no state carried between jobs
