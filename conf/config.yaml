# The whole run; every value is checked against ebcadrl.config.Config (the schema comes first).
defaults:
  - config_schema
  - env: square_crossing
  - entities: paper
  - reward: eb_cadrl
  - model: sarl
  - policy: lookahead
  - algo: v_learning
  - logger: wandb
  - trainer: default
  - _self_

method: eb_cadrl
seed: 0
resume: false

hydra:
  job:
    chdir: false
    config:
      override_dirname:  # sweep job dirs are named after what defines the run, not how it was watched
        exclude_keys: [logger, trainer.progress, trainer.threads, trainer.device, resume]
  run:
    dir: outputs/${method}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${method}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}-${short_dirname:${hydra.job.override_dirname}}
