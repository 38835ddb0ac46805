hydra:
  run:
    dir: outputs/fast_a_long
  sweep:
    dir: multirun/${method}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}-${short_dirname:${hydra.job.override_dirname}}
  launcher:
    _target_: hydra._internal.core_plugins.basic_launcher.BasicLauncher
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
  help:
    app_name: ${hydra.job.name}
    header: '${hydra.help.app_name} is powered by Hydra.

      '
    footer: 'Powered by Hydra (https://hydra.cc)

      Use --hydra-help to view Hydra specific help

      '
    template: '${hydra.help.header}

      == Configuration groups ==

      Compose your configuration from those groups (group=option)


      $APP_CONFIG_GROUPS


      == Config ==

      Override anything in the config (foo.bar=value)


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: RUN
  searchpath: []
  callbacks:
    output_location:
      _target_: ebcadrl.training.output_location.OutputLocationCheck
    sweep_failures:
      _target_: ebcadrl.training.sweeps.SweepFailures
  output_subdir: null
  overrides:
    hydra:
    - hydra.run.dir=outputs/fast_a_long
    - hydra.mode=RUN
    task:
    - +experiment=eb_cadrl
    - algo.precision=bfloat16
    - algo.compile=true
    - policy.precision=bfloat16
    - policy.compile=true
    - env.orca.compile=true
    - trainer.portable_checkpoint=true
    - logger=csv
    - algo.il_episodes=500
    - algo.il_epochs=20
    - algo.eps_start=0.15
    - algo.eps_decay_episodes=2000
    - algo.updates_per_episode=25
    - algo.lmbda=0.8
    - algo.target_update_episodes=16
    - algo.replay_capacity=50000
    - trainer.val_every_episodes=500
    - trainer.progress=false
    - resume=true
  job:
    name: train
    chdir: false
    override_dirname: +experiment=eb_cadrl,algo.compile=true,algo.eps_decay_episodes=2000,algo.eps_start=0.15,algo.il_episodes=500,algo.il_epochs=20,algo.lmbda=0.8,algo.precision=bfloat16,algo.replay_capacity=50000,algo.target_update_episodes=16,algo.updates_per_episode=25,env.orca.compile=true,policy.compile=true,policy.precision=bfloat16,trainer.portable_checkpoint=true,trainer.val_every_episodes=500
    id: ???
    num: ???
    config_name: config
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys:
        - logger
        - logger.log_model
        - trainer.progress
        - trainer.threads
        - trainer.device
        - resume
        - overwrite
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/wt_fast
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /work/wt_fast/src/ebcadrl/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: /work/wt_fast/outputs/fast_a_long
    choices:
      experiment: eb_cadrl
      trainer: default
      logger: csv
      algo: v_learning
      policy: lookahead
      model: sarl
      reward: eb_cadrl
      entities: paper
      env: square_crossing
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: basic
      hydra/output: default
  verbose: false
