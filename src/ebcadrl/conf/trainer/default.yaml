device: auto
threads: 1
num_workers: 1
steps_per_batch: 1
eval_num_envs: 100
val_every_episodes: 1024
val_episodes: 500
test_episodes: 1000
checkpoint_every_episodes: 256
log_every_episodes: 64
progress: true
test_checkpoint: best  # the final test plays best.pt (best validation WS) or the last weights
ws: {adult: 1.0, bicycle: 2.0, child: 4.0, obstacle: 0.5}
