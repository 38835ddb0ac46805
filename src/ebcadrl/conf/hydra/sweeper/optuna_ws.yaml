# Optuna (TPE) over the entity-specific reward weights, maximising the best validation WS of each job
# (what `ebcadrl.train` returns; the test split never chooses anything). Needs the `launchers` extra.
#   python -m ebcadrl.train -m hydra/sweeper=optuna_ws +experiment=eb_cadrl hydra.sweeper.n_trials=40
# Change a searched range with e.g. `hydra.sweeper.params.reward.collision.child='interval(-6,-1)'`.
# The sampled weights are in each trial's config.yaml and, with the best, in optimization_results.yaml.
defaults:
  - optuna
direction: maximize
study_name: ebcadrl_reward_weights
storage: null
n_trials: 20
n_jobs: 1
sampler:
  seed: 0
params:
  reward.collision.adult: interval(-2.0, -0.5)
  reward.collision.bicycle: interval(-3.0, -0.5)
  reward.collision.child: interval(-4.0, -1.0)
  reward.collision.obstacle: interval(-1.0, -0.25)
