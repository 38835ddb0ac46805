# The paper's 11 m square crossing (docs/design.md §3.2); robot (0, -5) -> (0, 5), invisible to the crowd.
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
  walls:  # axis-aligned rectangles (docs/design.md §3.2, walls); count 0: none
    count: 0
    length: 3.0
    width: 1.0
    orientation: random  # horizontal | vertical | random (each wall either)
    seen_by_crowd: true  # the crowd avoids them as RVO2 polygon obstacles (false: walks through)
    view_radius: null  # the policy's view discs: radius (null: width / 2)
    view_offsets: null  # and centres along the long axis, m (null: evenly spaced, 5 for 3 m x 1 m)
robot:
  radius: 0.3
  v_pref: 0.6
  start: [0.0, -5.0]
  goal: [0.0, 5.0]
  random_start_goal: false
orca:
  neighbor_dist: 10.0
  max_neighbors: 10
  time_horizon: 5.0
  time_horizon_obst: 5.0  # s, for walls (RVO2's timeHorizonObst)
  safety_space: 0.0
  static_responsibility: full
  compile: false  # torch.compile the ORCA step (same bits, faster; compiled once per process)
