env:
  num_envs: 64
  time_step: 0.25
  time_limit: 35.0
  robot_visible: false
  danger_distance: 0.3
  scene_seed: 0
  scenario:
    kind: square_crossing
    square_width: 11.0
    circle_radius: 4.0
    spawn_margin: 0.1
    walls:
      count: 0
      length: 3.0
      width: 1.0
    max_attempts: 200
  robot:
    radius: 0.3
    v_pref: 0.6
    start:
    - 0.0
    - -5.0
    goal:
    - 0.0
    - 5.0
    random_start_goal: false
  orca:
    neighbor_dist: 10.0
    max_neighbors: 10
    time_horizon: 5.0
    safety_space: 0.0
    static_responsibility: full
    compile: true
entities:
  adult:
    count:
    - 8
    - 8
    radius:
    - 0.2
    - 0.4
    v_pref:
    - 0.4
    - 0.8
  bicycle:
    count:
    - 8
    - 8
    radius:
    - 0.3
    - 0.6
    v_pref:
    - 0.5
    - 1.5
  child:
    count:
    - 8
    - 8
    radius:
    - 0.1
    - 0.4
    v_pref:
    - 0.3
    - 1.0
  obstacle:
    count:
    - 3
    - 3
    radius:
    - 0.3
    - 0.7
    v_pref:
    - 0.0
    - 0.0
reward:
  collision:
    adult: -1.0
    bicycle: -1.5
    child: -2.0
    obstacle: -0.5
  discomfort:
    adult:
      distance: 0.1
      penalty: 0.5
    bicycle:
      distance: 0.2
      penalty: 1.0
    child:
      distance: 0.2
      penalty: 1.0
    obstacle:
      distance: 0.0
      penalty: 0.0
  success: 1.0
  time_bonus: true
  t_pref: 10.0
  proximity: true
  timeout: 0.0
model:
  name: sarl
  entity_type: true
  mlp1:
  - 300
  - 200
  mlp2:
  - 200
  - 100
  attention:
  - 200
  - 200
  mlp3:
  - 300
  - 200
  - 200
  with_global_state: true
  cadrl_hidden:
  - 150
  - 100
  - 100
  lstm_hidden: 50
  lstm_mlp:
  - 150
  - 100
  - 100
  init_from: null
policy:
  human_model: oracle
  precision: bfloat16
  bootstrap_terminal: true
  compile: true
  kernel: auto
algo:
  gamma: 0.9
  il_episodes: 500
  il_epochs: 20
  il_lr: 0.01
  episodes: 50000
  lr: 0.001
  momentum: 0.9
  batch_size: 100
  updates_per_episode: 25
  replay_capacity: 50000
  target_update_episodes: 16
  eps_start: 0.15
  eps_end: 0.05
  eps_decay_episodes: 2000
  warmup_episodes: 0
  timeout_labels: terminal
  labels: store
  lmbda: 0.8
  loss: l2
  precision: bfloat16
  compile: true
logger:
  backend: csv
  mode: offline
  project: ebcadrl
  group: null
  name: null
  video: false
trainer:
  device: auto
  threads: 1
  num_workers: 1
  steps_per_batch: 1
  eval_num_envs: 100
  val_every_episodes: 500
  val_episodes: 500
  test_episodes: 1000
  checkpoint_every_episodes: 256
  portable_checkpoint: true
  log_every_episodes: 64
  progress: true
  test_checkpoint: best
  ws:
    adult: 1.0
    bicycle: 2.0
    child: 4.0
    obstacle: 0.5
method: eb_cadrl
seed: 0
resume: false
