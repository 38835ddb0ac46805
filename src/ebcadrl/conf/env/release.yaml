# The authors' release's world (kolomeytsev/EB-CADRL, headline config ..._new_reward_fix_static;
# docs/design.md §11 lists each behaviour and what is not reproduced). Robot (0, -5) -> (0, 5), 35 s.
# Use with entities=release (8/8/8 and no obstacle discs: a group option cannot set another group).
defaults:
  - square_crossing
  - _self_
proximity_scale: 10.0  # the release's constant d_max: R_prox = 1 - d_g / 10
reward_clock: start  # timeout and R_time read global_time, the step's start
success_proximity: true  # success pays 1 - d_g/10 + R_time
scenario:
  spawn_apart: same_type  # starts apart from the robot's start and their own type; goals unchecked
  walls:
    count: 3
    length: 3.0
    width: 1.0
    orientation: random
    placement: lattice  # centres on the 0.1 m cells of the 9 m map: [-4.5, 4.4]
    seen_by_crowd: false  # the crowd walks through them
    robot_collision: grid  # the occupancy-grid test: the wall box grown by 0.25 m, post-step
    grid_size_m: 9.0
    grid_resolution: 0.1
    view_radius: 0.7071067811865476  # two circles of radius 1/sqrt(2) per wall
    view_offsets: [-0.7928932188134525, 0.6213203435596424]
orca:
  preferred_velocity: unit  # unit length towards the goal, clipped to v_pref by RVO2
