# W&B, offline unless mode=online (upload later with `wandb sync`): the defaults of LoggerConfig
# (ebcadrl/config.py).
