# @package _global_
# Seconds: a tiny scene and a handful of episodes, for tests. Combine with a method preset's
# settings by overriding model/reward (e.g. model=cadrl reward=sarl_gp).
defaults:
  - override /logger: none
entities:
  adult:    {count: [2, 2]}
  bicycle:  {count: [1, 1]}
  child:    {count: [1, 1]}
  obstacle: {count: [1, 1]}
env:
  num_envs: 4
  time_limit: 15.0
model:
  mlp1: [32, 32]
  mlp2: [32, 16]
  attention: [32, 32]
  mlp3: [32, 32, 32]
  cadrl_hidden: [32, 32]
  lstm_hidden: 16
  lstm_mlp: [32, 32]
algo:
  il_episodes: 8
  il_epochs: 2
  episodes: 24
  updates_per_episode: 4
  replay_capacity: 2000
  target_update_episodes: 8
  eps_decay_episodes: 16
trainer:
  eval_num_envs: 8
  val_every_episodes: 12
  val_episodes: 8
  test_episodes: 8
  checkpoint_every_episodes: 8
  log_every_episodes: 4
  progress: false
