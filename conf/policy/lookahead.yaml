# One-step lookahead over the 81 holonomic actions.
human_model: oracle
precision: float32
bootstrap_terminal: true
compile: false  # ebcadrl.evaluate only: a compiled copy of the network with frozen weights
