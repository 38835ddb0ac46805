# CrowdNav's SARL reward: -0.25 on collision, +1 at the goal, discomfort under 0.2 m, 0 on timeout; no
# time bonus, no goal proximity (the rest as RewardConfig, ebcadrl/sim/reward.py).
collision: {adult: -0.25, bicycle: -0.25, child: -0.25, obstacle: -0.25}
discomfort:
  adult:    {distance: 0.2, penalty: 0.5}
  bicycle:  {distance: 0.2, penalty: 0.5}
  child:    {distance: 0.2, penalty: 0.5}
  obstacle: {distance: 0.2, penalty: 0.5}
time_bonus: false
proximity: false
