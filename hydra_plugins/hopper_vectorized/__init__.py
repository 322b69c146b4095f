"""``hydra/launcher=vectorized``: a seed sweep of one configuration as one process (see the launcher module)."""
