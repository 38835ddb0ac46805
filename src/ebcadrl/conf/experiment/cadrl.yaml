# @package _global_
# CADRL baseline; trained with the type-blind goal-proximity reward of SARL-GP.
defaults:
  - override /model: cadrl
  - override /reward: sarl_gp
method: cadrl
