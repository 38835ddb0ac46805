backend: csv
video: false  # validation videos go to W&B only
