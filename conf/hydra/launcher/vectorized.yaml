# hydra/launcher=vectorized: a sweep's jobs as vectorised groups in this one process
# (hydra_plugins/hopper_vectorized; the engine is hopper_rl/train/engine.py).
#   python -m hopper_rl.run -m +exp=terrainB seed='range(16)' hydra/launcher=vectorized
# Jobs whose configs differ only in seed and map train together, up to max_agents per group.
defaults:
  - hopper_vectorized

max_agents: 128
processes: 1        # >1: a sweep's groups in that many processes at once (a single group is cut into as many parts)
