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
# method, seed, resume and overwrite: the defaults of Config (ebcadrl/config.py)

hydra:
  # ebcadrl.train writes .hydra/ itself once the run dir's contract is checked, so that a refused
  # command leaves the run's record untouched (training/run_dir.py)
  output_subdir: null
  callbacks:
    output_location:  # a run or sweep folder that cannot be made is refused in one line (first)
      _target_: ebcadrl.training.output_location.OutputLocationCheck
    sweep_failures:  # a failed sweep job is reported, the others run; the sweep then exits non-zero
      _target_: ebcadrl.training.sweeps.SweepFailures
  job:
    chdir: false
    config:
      override_dirname:  # sweep job dirs are named after what defines the run, not how it was watched
        exclude_keys: [logger, logger.backend, logger.mode, logger.project, logger.group, logger.name,
                       logger.video, logger.log_model, trainer.progress, trainer.threads, trainer.device,
                       resume, overwrite]
  run:
    dir: outputs/${method}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${method}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}-${short_dirname:${hydra.job.override_dirname}}
