# LSTM-RL: an LSTM over the entities by decreasing distance (widths: lstm_hidden, lstm_mlp).
name: lstm_rl
entity_type: false
