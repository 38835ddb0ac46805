# @package _global_
# A reduced study that one core trains in minutes per run (experiments/entity_mini/): the paper's
# 11 m square crossing with 3 adults, 3 bicycles, 3 children and 2 obstacles, the paper's network
# widths, reward and gamma, but fewer demonstrations, RL episodes and updates per episode.
# Combine with a method: `+experiment=eb_cadrl,sarl_gp,eb_cadrl_no_type +study=entity_mini`.
entities:
  adult:    {count: [3, 3]}
  bicycle:  {count: [3, 3]}
  child:    {count: [3, 3]}
  obstacle: {count: [2, 2]}
env:
  num_envs: 16
algo:
  il_episodes: 500
  il_epochs: 10
  episodes: 600
  updates_per_episode: 25
  target_update_episodes: 20
  eps_start: 0.5
  eps_end: 0.05
  eps_decay_episodes: 600
trainer:
  val_every_episodes: 500
  val_episodes: 100
  test_episodes: 1000
  checkpoint_every_episodes: 250
  log_every_episodes: 50
