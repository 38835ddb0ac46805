# @package _global_
# SARL-GP: SARL with the time and goal-proximity rewards, type-blind weights.
defaults:
  - override /model: sarl
  - override /reward: sarl_gp
method: sarl_gp
model:
  entity_type: false
