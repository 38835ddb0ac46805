# The paper's settings (§3.3, Implementation details).
gamma: 0.9
il_episodes: 3000
il_epochs: 50
il_lr: 0.01
episodes: 50000
lr: 0.001
momentum: 0.9
batch_size: 100
updates_per_episode: 100
replay_capacity: 100000
target_update_episodes: 64
eps_start: 0.5
eps_end: 0.05
eps_decay_episodes: 25000
labels: store
loss: l2
precision: auto  # bfloat16 where the device computes it natively (AMX, AVX512-BF16, CUDA), else float32
compile: false
