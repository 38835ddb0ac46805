# @package _global_
# SARL (Chen et al. 2019) with CrowdNav's reward, no entity types.
defaults:
  - override /model: sarl
  - override /reward: sarl
method: sarl
model:
  entity_type: false
