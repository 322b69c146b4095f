# hydra/launcher=ray_cluster: jobs on an already-running Ray cluster (`ray start --head` on the
# head node, `ray start --address=HEAD:6379` on the workers); run the sweep from a node of that
# cluster. Needs the `ray` extra (pip install -e '.[ray]').
#   python -m hopper_rl.run -m hydra/launcher=ray_cluster +exp=perturb4pct seed=0,1,2,3,4,5,6,7
# On another cluster: hydra.launcher.ray.init.address=HEAD_IP:6379. Every node must see the
# repository and the sweep directory at the same path (a shared file system): Hydra writes each
# job's outputs from the worker that runs it. Run here against a local head node:
# scripts/ray_head_local.sh (log in benchmarks/results/ray_cluster_run.log).
defaults:
  - ray

ray:
  init:
    address: auto             # the cluster this node belongs to (or HEAD_IP:6379)
    # hydra-ray-launcher sets object_store_memory (75 MB) unless the key is present, and ray.init
    # refuses any value when it connects to an existing cluster: the cluster sets its own.
    object_store_memory: null
  remote:
    num_cpus: 1
    max_calls: 1            # a fresh worker process per job: no state carried between jobs
