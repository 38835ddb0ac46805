# @package _global_
# A recipe that trains the paper's network on the paper's scene on one CPU core in a small fraction of
# the paper's budget (experiments/recipe/README.md: times and results): the paper's network, features,
# reward, discount, action set and scene, but 500 demonstrations, a low exploration rate, TD(lambda)
# labels, a quick target cadence and 2000 RL episodes of 25 updates. Applies to every method:
# `+experiment=sarl_gp +recipe=fast`.
# Precision stays `auto` (bfloat16 where the CPU or GPU computes it natively, else float32).
algo:
  il_episodes: 500
  il_epochs: 20
  episodes: 2000
  updates_per_episode: 25
  lmbda: 0.8
  target_update_episodes: 16
  replay_capacity: 50000
  eps_start: 0.15
  eps_end: 0.05
  eps_decay_episodes: 2000
  compile: true
policy:
  compile: true
env:
  orca:
    compile: true
trainer:
  val_every_episodes: 500
  portable_checkpoint: true
