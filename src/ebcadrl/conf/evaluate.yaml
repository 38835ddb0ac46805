# ebcadrl.evaluate: the evaluation's keys (ebcadrl.evaluate.EvaluateConfig) over the training config.
defaults:
  - policy_program
  - evaluate_options
  - _self_

hydra:
  help:
    app_name: ebcadrl.evaluate
    header: |
      ebcadrl.evaluate: the paper's Table-1 metrics of one policy, e.g.
        ebcadrl-evaluate run=<run dir> split=test episodes=500

      The policy, exactly one of: run=<run dir> (checkpoint=best|last|<path> picks another of its
      checkpoints), checkpoint=<path> (with +experiment=<preset>), release=<the authors' state_dict>,
      policy=orca (the ORCA robot).
      The evaluation: split=val|test, episodes (default 500 val, 1000 test), batch (envs stepped
      together), device, out (default: <run dir>/eval/<split>-..., else outputs/eval/<name>), name,
      log (to the run's logger), progress.
      Every other key configures the evaluated policy's config: entities.child.count=[3,3],
      env=circle_crossing, +experiment=sarl_gp. Quote a path with = or , in it:
        "run='multirun/eb_cadrl/<date>/0-seed=1'"
