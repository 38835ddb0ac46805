# CrowdNav's SARL reward: -0.25 on collision, +1 at the goal, discomfort under 0.2 m, 0 on timeout.
collision: {adult: -0.25, bicycle: -0.25, child: -0.25, obstacle: -0.25}
discomfort:
  adult:    {distance: 0.2, penalty: 0.5}
  bicycle:  {distance: 0.2, penalty: 0.5}
  child:    {distance: 0.2, penalty: 0.5}
  obstacle: {distance: 0.2, penalty: 0.5}
success: 1.0
time_bonus: false
t_pref: 10.0
proximity: false
timeout: 0.0
