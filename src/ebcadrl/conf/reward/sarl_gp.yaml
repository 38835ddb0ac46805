# SARL-GP: the EB-CADRL branches (time bonus, goal proximity) with type-blind weights.
collision: {adult: -0.25, bicycle: -0.25, child: -0.25, obstacle: -0.25}
discomfort:
  adult:    {distance: 0.1, penalty: 0.5}
  bicycle:  {distance: 0.1, penalty: 0.5}
  child:    {distance: 0.1, penalty: 0.5}
  obstacle: {distance: 0.1, penalty: 0.5}
success: 1.0
time_bonus: true
t_pref: 10.0
proximity: true
timeout: 0.0
