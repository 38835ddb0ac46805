"""One episode made visible: ``episode.record_episode`` plays one scene into an ``Episode`` (or
``episode.episode_from_steps`` builds one from the stepped TensorDicts of any rollout),
``drawing.render_frames`` draws every step as an RGB array and ``drawing.save_snapshot`` one frame as a
PNG, ``video.write_gif`` / ``video.write_mp4`` write the frames. ``ebcadrl.render`` and the trainer's
validation video (``training.wandb_run.log_episode_video``) use them."""
