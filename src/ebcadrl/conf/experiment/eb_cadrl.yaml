# @package _global_
# EB-CADRL (the paper's method): SARL with entity types and the entity-based reward.
defaults:
  - override /model: sarl
  - override /reward: eb_cadrl
method: eb_cadrl
model:
  entity_type: true
