"""``ebcadrl-render run=<run dir> seed=<scene id>``: one scene as a snapshot PNG, a GIF and an MP4.

A Hydra app (``conf/render.yaml``) as ``ebcadrl.evaluate`` is, with its policy sources (``run=<dir>``
with optional ``checkpoint=best|last|<path>``, ``checkpoint=<path> +experiment=<preset>``,
``release=<path>`` or ``policy=orca``) and its own keys (``RenderConfig``): ``seed=<scene id>`` (scene
``k`` of the split, default 0; here not the training seed); ``split=val|test|train`` (default test);
``snapshot_time=<seconds>`` (default 10 s or the episode's end if sooner); ``format=png|gif|mp4|all``
(default all); ``fps=<frames/s>`` (default real time, 1/Δt); ``out=<dir>`` (default ``<run>/render``,
else ``outputs/render/<name>``); ``device=``. Other overrides configure the played policy's config
(``entities.child.count=[3,3]``); ``--help``, ``--cfg job`` and ``-m`` (``-m seed=0,1,2``) work.

It prints a header line (the policy source, its method, the scene, device, threads, precision) and the
episode's outcome before writing anything: an ``out`` that cannot hold files (below a file, not
writable) is refused before the episode is played, and a write that fails anyway ends with one line
naming the file, the outcome printed above.

The recording, drawing and video writing are the library package ``ebcadrl.viz``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from ebcadrl.config import CONF_DIR
from ebcadrl.metric_labels import method_label
from ebcadrl.runtime import configure_torch, resolve_device
from ebcadrl.training.builders import make_env, resolve_precisions
from ebcadrl.training.output_location import check_output_location, results_printed_above
from ebcadrl.training.policy_sources import (
    SourceConfig,
    config_overrides,
    register_source_program,
    resolve_source,
    source_options,
)
from ebcadrl.training.run_summary import play_header
from ebcadrl.training.sweeps import run_job
from ebcadrl.viz.drawing import render_frames, save_snapshot
from ebcadrl.viz.episode import record_episode
from ebcadrl.viz.video import write_gif, write_mp4

DEFAULT_SNAPSHOT_T = 10.0  # s, the paper's simulator figure
FORMATS = ("png", "gif", "mp4")
MAX_SCENE_ID = 1 << 32  # the scene counter of sim/rng.py is taken modulo 2**32
MIN_FPS = 1e-3


@dataclass
class RenderConfig(SourceConfig):
    """``ebcadrl.render``'s keys over the training config (the module docstring); ``seed``, the
    training config's key, names the scene."""

    snapshot_time: float | None = None  # s; default min(DEFAULT_SNAPSHOT_T, the episode's end)
    format: str = "all"  # png | gif | mp4 | all
    fps: float | None = None  # frames/s of the GIF and MP4; default real time, 1 / env.time_step


register_source_program("render", RenderConfig)


def check_options(dcfg: DictConfig) -> None:
    """``ValueError`` naming the first of ``dcfg``'s render keys out of its range."""
    if dcfg.split not in ("train", "val", "test"):
        raise ValueError(f"split={dcfg.split}: expected train, val or test")
    if dcfg.format not in (*FORMATS, "all"):
        raise ValueError(f"format={dcfg.format}: expected png, gif, mp4 or all")
    if dcfg.seed < 0:
        raise ValueError(f"seed={dcfg.seed}: must be >= 0")
    if dcfg.seed >= MAX_SCENE_ID:
        raise ValueError(f"seed={dcfg.seed}: must be below {MAX_SCENE_ID} (scene ids are counted modulo "
                         "2**32: scene k + 2**32 would be scene k)")
    if dcfg.fps is not None and not dcfg.fps >= MIN_FPS:
        raise ValueError(f"fps={dcfg.fps}: must be >= {MIN_FPS}")
    if dcfg.snapshot_time is not None and not dcfg.snapshot_time >= 0:
        raise ValueError(f"snapshot_time={dcfg.snapshot_time}: must be >= 0.0")


def render(dcfg: DictConfig, choices: Mapping[str, Any], task_overrides: Sequence[str]) -> list[Path]:
    """One scene's files: ``dcfg`` the composed ``RenderConfig``, ``choices`` its config-group choices
    and ``task_overrides`` the command line's overrides (``hydra.overrides.task``); returns the files
    written."""
    check_options(dcfg)
    split, fmt, scene = dcfg.split, dcfg.format, dcfg.seed
    overrides = config_overrides(task_overrides, RenderConfig, also=("seed",))  # seed: the scene here
    source = resolve_source(source_options(dcfg, choices), overrides)
    cfg = source.cfg
    if dcfg.out:
        out = Path(dcfg.out)
    elif source.run_dir is not None:
        out = source.run_dir / "render"
    else:
        out = Path("outputs") / "render" / source.name
    check_output_location(out, "out", create=False)
    configure_torch(cfg.trainer.threads, cfg.seed)
    device = resolve_device(dcfg.device or cfg.trainer.device)
    resolve_precisions(cfg, device)
    print(play_header(source, f"{split} scene {scene}", device=str(device)), flush=True)
    env = make_env(cfg, split=split, num_envs=1, device=device, action_mode=source.action_mode)
    episode = record_episode(env, source.make_policy(env), scene)
    print(f"{source.name}: {split} scene {scene}, {episode.outcome}"
          + (f" ({episode.collided_type})" if episode.collided_type else "")
          + f" after {episode.time[-1]:.2f} s, {episode.num_frames} frames", flush=True)
    fps = dcfg.fps if dcfg.fps is not None else 1.0 / cfg.env.time_step
    t = dcfg.snapshot_time
    if t is None:
        t = min(DEFAULT_SNAPSHOT_T, float(episode.time[-1]))
    stem = f"{split}_scene{scene}"
    label = method_label(cfg.method)
    wanted = FORMATS if fmt == "all" else (fmt,)
    frames = render_frames(episode, label=label) if "gif" in wanted or "mp4" in wanted else []
    writers = {
        "png": (f"{stem}_t{episode.time[episode.frame_at(t)]:.2f}.png",
                lambda path: save_snapshot(episode, t, path, label=label)),
        "gif": (f"{stem}.gif", lambda path: write_gif(frames, path, fps)),
        "mp4": (f"{stem}.mp4", lambda path: write_mp4(frames, path, fps)),
    }
    written = []
    for name, write in (writers[f] for f in wanted):
        with results_printed_above(out / name):
            out.mkdir(parents=True, exist_ok=True)
            written.append(write(out / name))
        print(f"  wrote {written[-1]}", flush=True)
    return written


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="render")
def main(dcfg: DictConfig) -> None:
    """The console script ``ebcadrl-render`` (and ``python -m ebcadrl.render``): a refused argument ends
    a single run with one line; in a multirun it is recorded and the sweep goes on."""
    hc = HydraConfig.get()
    run_job("ebcadrl.render", hc, lambda: render(dcfg, hc.runtime.choices, hc.overrides.task),
            refusals=(ValueError,), failed=[])


if __name__ == "__main__":
    main()
