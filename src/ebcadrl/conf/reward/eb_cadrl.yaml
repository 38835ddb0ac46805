# The paper's entity-based reward (§3.1, eq. reward_function).
collision: {adult: -1.0, bicycle: -1.5, child: -2.0, obstacle: -0.5}
discomfort:
  adult:    {distance: 0.1, penalty: 0.5}
  bicycle:  {distance: 0.2, penalty: 1.0}
  child:    {distance: 0.2, penalty: 1.0}
  obstacle: {distance: 0.0, penalty: 0.0}
success: 1.0
time_bonus: true
t_pref: 10.0
proximity: true
timeout: 0.0
