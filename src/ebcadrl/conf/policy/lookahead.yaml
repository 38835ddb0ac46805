# One-step lookahead over the 81 holonomic actions.
human_model: oracle
precision: auto  # bfloat16 where the device computes it natively (AMX, AVX512-BF16, CUDA), else float32
bootstrap_terminal: true
compile: false  # compiled value network: evaluate freezes a copy's weights; training compiles the live network
kernel: auto  # frozen bfloat16 SARL: auto (the AMX kernel where the CPU has AMX), amx, inductor (docs/compilation.md)
