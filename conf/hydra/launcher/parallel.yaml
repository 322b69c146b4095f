# hydra/launcher=parallel: jobs in parallel on this machine (hydra-joblib-launcher, loky processes).
#   python -m hopper_rl.run -m hydra/launcher=parallel +exp=perturb1pct,perturb2pct seed=0,1,2
# Each job sets torch to `threads` (1) itself, so n_jobs = cores is the right count; raise it on a
# bigger box (hydra.launcher.n_jobs=16). Jobs share one worker pool: see experiments/README.md on
# what a failing job does to the others.
defaults:
  - joblib

n_jobs: 2
