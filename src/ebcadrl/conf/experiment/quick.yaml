# @package _global_
# A first look on a laptop CPU (minutes on one core; experiments/quick/ records a run): EB-CADRL on a small
# crowd (2 adults, 2 bicycles, 2 children, 1 obstacle), CrowdNav-sized SARL widths, short imitation
# and RL phases with half the paper's updates per episode. Validation at episode 0 is the imitation
# start (checkpoints/imitation.pt); on the 500 test scenes RL took SR 0.61 -> 0.71 and WS -0.05 -> 0.24.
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
  episodes: 1500
  updates_per_episode: 50
  target_update_episodes: 20
  eps_start: 0.5
  eps_end: 0.1
  eps_decay_episodes: 1500
trainer:
  val_every_episodes: 500
  val_episodes: 200
  test_episodes: 500
  checkpoint_every_episodes: 250
  log_every_episodes: 50
