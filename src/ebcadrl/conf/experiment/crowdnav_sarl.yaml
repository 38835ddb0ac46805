# @package _global_
# CrowdNav's SARL benchmark (Chen et al. 2019): 5 adults in circle crossing (radius 4 m), radius 0.3 and
# v_pref 1 for everyone, robot (0, -4) -> (0, 4) invisible to the crowd, 25 s limit, CrowdNav's SARL
# reward and widths, 3000 imitation + 10,000 RL episodes. Published: SR 0.99, time 10.55 s (500 tests).
defaults:
  - override /env: circle_crossing
  - override /entities: crowdnav
  - override /reward: sarl
  - override /model: sarl
method: crowdnav_sarl
env:
  num_envs: 16
  scenario:
    spawn_margin: 0.2  # CrowdNav rejects starts within r + r' + discomfort distance (0.2 m)
model:
  entity_type: false
  mlp1: [150, 100]
  mlp2: [100, 50]
  attention: [100, 100]
  mlp3: [150, 100, 100]
algo:
  il_episodes: 3000
  episodes: 10000
  target_update_episodes: 50
  eps_start: 0.5
  eps_end: 0.1
  eps_decay_episodes: 4000
trainer:
  val_every_episodes: 1000
  val_episodes: 100
  test_episodes: 500
  checkpoint_every_episodes: 500
  # CrowdNav tests the final model; validation WS saturates at 1.0 here (SR 1, no collision), so the
  # best-by-WS model would stay the imitation start
  test_checkpoint: last
