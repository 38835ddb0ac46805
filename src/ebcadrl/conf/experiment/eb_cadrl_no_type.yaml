# @package _global_
# Ablation: EB-CADRL without the entity-type one-hot (same reward).
defaults:
  - override /model: sarl
  - override /reward: eb_cadrl
method: eb_cadrl_no_type
model:
  entity_type: false
