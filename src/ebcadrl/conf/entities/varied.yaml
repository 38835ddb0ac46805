# The paper's training range: 3 to 9 of each type per episode.
adult:    {count: [3, 9], radius: [0.2, 0.4], v_pref: [0.4, 0.8]}
bicycle:  {count: [3, 9], radius: [0.3, 0.6], v_pref: [0.5, 1.5]}
child:    {count: [3, 9], radius: [0.1, 0.4], v_pref: [0.3, 1.0]}
obstacle: {count: [3, 9], radius: [0.3, 0.7], v_pref: [0.0, 0.0]}
