# CrowdNav's SARL benchmark: 5 adults of radius 0.3 and v_pref 1, no other entities.
adult:    {count: [5, 5], radius: [0.3, 0.3], v_pref: [1.0, 1.0]}
bicycle:  {count: [0, 0]}
child:    {count: [0, 0]}
obstacle: {count: [0, 0]}
