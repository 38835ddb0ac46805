# Local parallel jobs through joblib: one process per job, each with `trainer.threads` torch threads
# (1 by default), so `n_jobs` jobs use `n_jobs` cores. `hydra/launcher=local_parallel hydra.launcher.n_jobs=4`
defaults:
  - joblib
n_jobs: 2
