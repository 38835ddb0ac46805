# @package _global_
# LSTM-RL baseline; trained with the type-blind goal-proximity reward of SARL-GP.
defaults:
  - override /model: lstm_rl
  - override /reward: sarl_gp
method: lstm_rl
