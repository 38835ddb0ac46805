# LSTM-RL: an LSTM over the entities by decreasing distance.
name: lstm_rl
entity_type: false
lstm_hidden: 50
lstm_mlp: [150, 100, 100]
init_from: null
