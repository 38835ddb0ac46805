# The paper's entity-based reward (§3.1, eq. reward_function): the defaults of RewardConfig
# (ebcadrl/sim/reward.py).
