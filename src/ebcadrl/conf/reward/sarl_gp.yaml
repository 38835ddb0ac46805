# SARL-GP: the EB-CADRL branches (time bonus, goal proximity) with type-blind weights.
collision: {adult: -0.25, bicycle: -0.25, child: -0.25, obstacle: -0.25}
discomfort:
  adult:    {distance: 0.1, penalty: 0.5}
  bicycle:  {distance: 0.1, penalty: 0.5}
  child:    {distance: 0.1, penalty: 0.5}
  obstacle: {distance: 0.1, penalty: 0.5}
