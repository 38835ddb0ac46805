# @package _global_
# A first look in a few minutes on a laptop CPU: EB-CADRL on a small crowd (2 adults, 2 bicycles,
# 2 children, 1 obstacle), CrowdNav-sized SARL widths, short imitation and RL phases with fewer
# updates per episode than the paper. Validation at episode 0 is the imitation start.
defaults:
  - override /model: sarl
  - override /reward: eb_cadrl
method: quick
entities:
  adult:    {count: [2, 2]}
  bicycle:  {count: [2, 2]}
  child:    {count: [2, 2]}
  obstacle: {count: [1, 1]}
env:
  num_envs: 16
model:
  entity_type: true
  mlp1: [150, 100]
  mlp2: [100, 50]
  attention: [100, 100]
  mlp3: [150, 100, 100]
algo:
  il_episodes: 200
  il_epochs: 10
  episodes: 1200
  updates_per_episode: 20
  target_update_episodes: 20
  eps_start: 0.5
  eps_end: 0.1
  eps_decay_episodes: 600
trainer:
  eval_num_envs: 100
  val_every_episodes: 300
  val_episodes: 200
  test_episodes: 500
  checkpoint_every_episodes: 300
  log_every_episodes: 50
