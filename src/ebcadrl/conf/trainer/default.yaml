# Device, threads, evaluation and checkpoint cadence, WS weights: the defaults of TrainerConfig
# (ebcadrl/config.py).
