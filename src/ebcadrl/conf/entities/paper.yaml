# The paper's scene: 8 adults, 8 bicycles, 8 children, 3 obstacles (docs/design.md §3.1).
adult:    {count: [8, 8], radius: [0.2, 0.4], v_pref: [0.4, 0.8]}
bicycle:  {count: [8, 8], radius: [0.3, 0.6], v_pref: [0.5, 1.5]}
child:    {count: [8, 8], radius: [0.1, 0.4], v_pref: [0.3, 1.0]}
obstacle: {count: [3, 3], radius: [0.3, 0.7], v_pref: [0.0, 0.0]}
