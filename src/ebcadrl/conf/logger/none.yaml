backend: none
video: false  # validation videos go to W&B only
