# What the programs that play one policy share (ebcadrl.evaluate, ebcadrl.render): the training config,
# which their overrides other than their own keys configure, and no dirs of Hydra's own: they write to
# the run dir or out=.
defaults:
  - config
  - override hydra/job_logging: none
  - _self_

hydra:
  run:
    dir: .  # nothing to write there: no outputs/<date> dir
  sweep:
    dir: multirun/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}  # multirun.yaml (and failed_jobs/) only
    subdir: .  # no job dirs either
  job_logging:  # as Python's default: warnings and errors, bare, on stderr; no <program>.log file
    formatters:
      bare:
        format: "%(message)s"
    handlers:
      stderr:
        class: logging.StreamHandler
        formatter: bare
        stream: ext://sys.stderr
    root:
      level: WARNING
      handlers: [stderr]
