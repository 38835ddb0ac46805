# The paper's scene: 8 adults, 8 bicycles, 8 children, 3 obstacles (docs/design.md §3.1): the defaults
# of EntitiesConfig (ebcadrl/sim/entities.py).
