backend: tensorboard
video: false  # validation videos go to W&B only
