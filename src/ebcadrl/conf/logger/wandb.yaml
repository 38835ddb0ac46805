backend: wandb
mode: offline
project: ebcadrl
group: null
name: null
video: true
log_model: true
