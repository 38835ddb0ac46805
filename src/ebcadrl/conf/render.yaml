# ebcadrl.render: the rendering's keys (ebcadrl.render.RenderConfig) over the training config.
defaults:
  - policy_program
  - render_options
  - _self_

hydra:
  help:
    app_name: ebcadrl.render
    header: |
      ebcadrl.render: one scene as a snapshot PNG, a GIF and an MP4, e.g.
        ebcadrl-render run=<run dir> seed=3

      The policy, exactly one of: run=<run dir> (checkpoint=best|last|<path> picks another of its
      checkpoints), checkpoint=<path> (with +experiment=<preset>), release=<the authors' state_dict>,
      policy=orca (the ORCA robot).
      The rendering: seed (the scene id, default 0), split=train|val|test, snapshot_time (s),
      format=png|gif|mp4|all, fps (default real time), out (default <run dir>/render, else
      outputs/render/<name>), name, device.
      Every other key configures the played policy's config: entities.child.count=[3,3],
      env=circle_crossing. Quote a path with = or , in it: "run='multirun/eb_cadrl/<date>/0-seed=1'"
