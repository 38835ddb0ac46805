"""``python -m ebcadrl.render run=<run dir> seed=<scene id>``: one scene as a snapshot PNG, a GIF and an MP4.

Arguments (``key=value``): a policy source as for ``ebcadrl.evaluate`` (``run=<dir>`` with optional
``checkpoint=best|last|<path>``, ``checkpoint=<path> +experiment=<preset>``, ``release=<path>`` or
``policy=orca``); ``seed=<scene id>`` (scene ``k`` of the split, default 0); ``split=val|test|train``
(default test); ``t=<seconds>`` (snapshot time, default 10 s or the episode's end if sooner);
``format=png|gif|mp4|all`` (default all); ``fps=<frames/s>`` (default real time, 1/Δt);
``out=<dir>`` (default ``<run>/render``, else ``outputs/render/<name>``); ``device=``. Other arguments
are config overrides (``entities.child.count=[3,3]``).

The recording, drawing and video writing are the library package ``ebcadrl.viz``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from ebcadrl.arguments import parse_float, parse_int, split_arguments
from ebcadrl.metric_labels import method_label
from ebcadrl.runtime import configure_torch, resolve_device
from ebcadrl.training.builders import make_env, resolve_precisions
from ebcadrl.training.policy_sources import resolve_source
from ebcadrl.viz.drawing import render_frames, save_snapshot
from ebcadrl.viz.episode import record_episode
from ebcadrl.viz.video import write_gif, write_mp4

DEFAULT_SNAPSHOT_T = 10.0  # s, the paper's simulator figure
FORMATS = ("png", "gif", "mp4")
MAX_SCENE_ID = 1 << 32  # the scene counter of sim/rng.py is taken modulo 2**32


RENDER_OPTIONS = {
    "run": None, "checkpoint": None, "release": None, "policy": None, "seed": "0", "split": "test", "t": None,
    "format": "all", "fps": None, "out": None, "name": None, "device": None,
}


def main(argv: Sequence[str] | None = None) -> list[Path]:
    """The command line (see the module docstring); returns the files written."""
    options, overrides = split_arguments(sys.argv[1:] if argv is None else argv, RENDER_OPTIONS)
    split, fmt = options["split"], options["format"]
    if split not in ("train", "val", "test"):
        raise ValueError(f"split={split}: expected train, val or test")
    if fmt not in (*FORMATS, "all"):
        raise ValueError(f"format={fmt}: expected png, gif, mp4 or all")
    scene = parse_int("seed", options["seed"], minimum=0, below=MAX_SCENE_ID,
                      why="scene ids are counted modulo 2**32: scene k + 2**32 would be scene k")
    source = resolve_source(options, overrides)
    cfg = source.cfg
    configure_torch(cfg.trainer.threads, cfg.seed)
    device = resolve_device(options["device"] or cfg.trainer.device)
    resolve_precisions(cfg, device)
    env = make_env(cfg, split=split, num_envs=1, device=device, action_mode=source.action_mode)
    episode = record_episode(env, source.make_policy(env), scene)
    fps = parse_float("fps", options["fps"], minimum=1e-3) if options["fps"] else 1.0 / cfg.env.time_step
    t = min(DEFAULT_SNAPSHOT_T, float(episode.time[-1]))
    if options["t"] is not None:
        t = parse_float("t", options["t"])
    if options["out"]:
        out = Path(options["out"])
    elif source.run_dir is not None:
        out = source.run_dir / "render"
    else:
        out = Path("outputs") / "render" / source.name
    stem = f"{split}_scene{scene}"
    label = method_label(cfg.method)
    wanted = FORMATS if fmt == "all" else (fmt,)
    written = []
    if "png" in wanted:
        png = out / f"{stem}_t{episode.time[episode.frame_at(t)]:.2f}.png"
        written.append(save_snapshot(episode, t, png, label=label))
    if "gif" in wanted or "mp4" in wanted:
        frames = render_frames(episode, label=label)
        out.mkdir(parents=True, exist_ok=True)
        if "gif" in wanted:
            written.append(write_gif(frames, out / f"{stem}.gif", fps))
        if "mp4" in wanted:
            written.append(write_mp4(frames, out / f"{stem}.mp4", fps))
    print(f"{source.name}: {split} scene {scene}, {episode.outcome}"
          + (f" ({episode.collided_type})" if episode.collided_type else "")
          + f" after {episode.time[-1]:.2f} s, {episode.num_frames} frames")
    for p in written:
        print(f"  wrote {p}")
    return written


def cli() -> None:
    """The console script ``ebcadrl-render`` (and ``python -m ebcadrl.render``): a bad argument exits with
    one line."""
    try:
        main()
    except ValueError as err:
        sys.exit(f"ebcadrl.render: {err}")


if __name__ == "__main__":
    cli()
