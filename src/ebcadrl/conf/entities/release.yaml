# The authors' release (headline config): 8 adults, 8 bicycles, 8 children, no obstacle discs
# (its three static obstacles are walls, env=release); radius and v_pref ranges as in entities=paper.
defaults:
  - paper
  - _self_
obstacle: {count: [0, 0]}
