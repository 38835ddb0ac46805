# The paper's training range: 3 to 9 of each type per episode (radii and speeds as in entities/paper).
adult:    {count: [3, 9]}
bicycle:  {count: [3, 9]}
child:    {count: [3, 9]}
obstacle: {count: [3, 9]}
