# The paper's 11 m square crossing (docs/design.md §3.2); robot (0, -5) -> (0, 5), invisible to the
# crowd: the defaults of EnvConfig (ebcadrl/sim/env.py; walls: ScenarioConfig and WallConfig,
# sim/scenarios.py).
