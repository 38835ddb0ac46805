# CrowdNav's circle crossing (radius 4 m): robot (0, -4) -> (0, 4), v_pref 1, 25 s limit.
defaults:
  - square_crossing
  - _self_
time_limit: 25.0
scenario: {kind: circle_crossing, circle_radius: 4.0}
robot: {v_pref: 1.0, start: [0.0, -4.0], goal: [0.0, 4.0]}
