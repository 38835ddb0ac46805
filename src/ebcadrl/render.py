"""``python -m ebcadrl.render run=<run dir> seed=<scene id>``: one scene as a snapshot PNG, a GIF and an MP4.

Arguments (``key=value``): a policy source as for ``ebcadrl.evaluate`` (``run=<dir>`` with optional
``checkpoint=best|last|<path>``, ``checkpoint=<path> +experiment=<preset>``, ``release=<path>`` or
``policy=orca``); ``seed=<scene id>`` (scene ``k`` of the split, default 0); ``split=val|test|train``
(default test); ``t=<seconds>`` (snapshot time, default 10 s or the episode's end if sooner);
``format=png|gif|mp4|all`` (default all); ``fps=<frames/s>`` (default real time, 1/Δt);
``out=<dir>`` (default ``<run>/render``, else ``outputs/render/<name>``); ``device=``. Other arguments
are config overrides (``entities.child.count=[3,3]``).

The drawing is reusable: ``record_episode`` plays one scene into an ``Episode`` (or ``episode_from_steps``
builds one from the stepped TensorDicts of any rollout), ``render_frames(episode)`` draws every step as an
RGB array, and ``log_episode_video(logger, frames, step)`` sends them to W&B.
"""

from __future__ import annotations

import io
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ebcadrl.arguments import parse_float, parse_int, split_arguments
from ebcadrl.metric_labels import method_label
from ebcadrl.runtime import configure_torch, resolve_device
from ebcadrl.sim.entities import TYPE_NAMES, EntityType
from ebcadrl.sim.env import CrowdNavEnv
from ebcadrl.sim.reward import Outcome
from ebcadrl.training.builders import make_env, resolve_precisions
from ebcadrl.training.policy_sources import resolve_source
from ebcadrl.training.wandb_run import VIDEO_KEY, log_media

# Per type: colour, centre marker, legend name.
TYPE_STYLE = {
    EntityType.ADULT: ("tab:blue", "o", "adult"),
    EntityType.BICYCLE: ("tab:green", "^", "bicycle"),
    EntityType.CHILD: ("tab:orange", "s", "child"),
    EntityType.OBSTACLE: ("0.35", "X", "static obstacle"),
}
ROBOT_COLOR, ROBOT_EDGE = "gold", "black"
FRAME_SIZE_IN = (8.0, 6.4)  # at FRAME_DPI: 800 × 640 px, multiples of 16 for H.264
FRAME_DPI = 100
SNAPSHOT_DPI = 150
DEFAULT_SNAPSHOT_T = 10.0  # s, the paper's simulator figure
FORMATS = ("png", "gif", "mp4")


# --------------------------------------------------------------------------------------------- episode
@dataclass
class Episode:
    """The recorded states of one env row over one episode: F = T + 1 frames (frame 0 = after reset).

    time ``[F]`` s; robot_position ``[F, 2]`` m; robot_goal ``[2]`` m; robot_radius m; entity_position
    ``[F, N, 2]`` m; entity_radius ``[N]`` m; entity_type ``[N]`` (``EntityType``); present ``[N]`` bool;
    entity_goal ``[N, 2]`` m or None (the observation does not carry goals); outcome ``success`` /
    ``collision`` / ``timeout`` / ``running``; collided_type: a type name or None.
    """

    time: np.ndarray
    robot_position: np.ndarray
    robot_goal: np.ndarray
    robot_radius: float
    entity_position: np.ndarray
    entity_radius: np.ndarray
    entity_type: np.ndarray
    present: np.ndarray
    entity_goal: np.ndarray | None = None
    outcome: str = "running"
    collided_type: str | None = None
    scene_id: int | None = None

    @property
    def num_frames(self) -> int:
        return int(self.time.shape[0])

    def frame_at(self, t: float) -> int:
        """The frame index closest to time ``t`` (s), clipped to the episode."""
        return int(np.clip(np.argmin(np.abs(self.time - t)), 0, self.num_frames - 1))


_OUTCOME_NAMES = {int(Outcome.SUCCESS): "success", int(Outcome.COLLISION): "collision",
                  int(Outcome.TIMEOUT): "timeout"}


def _np(x: torch.Tensor) -> np.ndarray:
    return x.detach().to("cpu", torch.float64 if x.is_floating_point() else x.dtype).numpy()


def episode_from_steps(
    steps: Sequence[TensorDictBase], *, row: int = 0, entity_goal: np.ndarray | None = None
) -> Episode:
    """An ``Episode`` from the stepped TensorDicts of a rollout (each: the observation before a step at
    the root, the step's result under ``"next"``; batch ``[B]``), for env row ``row``. The episode ends
    at the row's first ``done`` (steps after it are ignored)."""
    if not steps:
        raise ValueError("episode_from_steps: no steps")
    first = steps[0]
    obs = [first]
    for td in steps:
        obs.append(td["next"])
        if bool(td["next", "done"][row].any()):
            break
    last = obs[-1]
    ent = first["entities"]
    collided, outcome = -1, "running"
    if "info" in last.keys():
        collided = int(last["info", "collided_type"][row])
        outcome = _OUTCOME_NAMES.get(int(last["info", "outcome"][row]), "running")
    hit = TYPE_NAMES[collided] if outcome == "collision" and 0 <= collided < len(TYPE_NAMES) else None
    return Episode(
        time=np.array([float(o["time"][row]) for o in obs]),
        robot_position=np.stack([_np(o["robot", "position"][row]) for o in obs]),
        robot_goal=_np(first["robot", "goal"][row]),
        robot_radius=float(first["robot", "radius"][row]),
        entity_position=np.stack([_np(o["entities", "position"][row]) for o in obs]),
        entity_radius=_np(ent["radius"][row]),
        entity_type=_np(ent["type"][row]).astype(np.int64),
        present=_np(ent["present"][row]).astype(bool),
        entity_goal=None if entity_goal is None else np.asarray(entity_goal, dtype=np.float64),
        outcome=outcome,
        collided_type=hit,
        scene_id=int(first["info", "scene_id"][row]) if "info" in first.keys() else None,
    )


def record_episode(env: CrowdNavEnv, policy, scene_id: int, *, max_steps: int | None = None) -> Episode:
    """Play scene ``scene_id`` of ``env``'s split with the greedy ``policy`` on row 0 of ``env`` (other
    rows play the next scenes and are ignored) and record it, entity goals included."""
    if scene_id < 0:
        raise ValueError(f"seed={scene_id}: scene ids are >= 0")
    env.next_scene_id = int(scene_id)
    td = env.reset()
    goals = _np(env.simulator_state()["state"]["ent_goal"][0])  # observations carry no goals
    limit = max_steps if max_steps is not None else int(math.ceil(env.cfg.time_limit / env.time_step)) + 1
    steps = []
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        for _ in range(limit):
            td = policy(td)
            stepped, td = env.step_and_maybe_reset(td)
            steps.append(stepped.clone())
            if bool(stepped["next", "done"][0].any()):
                break
    return episode_from_steps(steps, row=0, entity_goal=goals)


# --------------------------------------------------------------------------------------------- drawing
def _extent(ep: Episode) -> float:
    """Half-width of the drawn square, m: everything present (paths, goals, discs) plus a margin."""
    pts = [ep.robot_position.reshape(-1, 2), ep.robot_goal.reshape(-1, 2),
           ep.entity_position[:, ep.present].reshape(-1, 2)]
    if ep.entity_goal is not None:
        pts.append(ep.entity_goal[ep.present])
    r = float(ep.entity_radius[ep.present].max()) if ep.present.any() else ep.robot_radius
    return float(np.ceil(np.abs(np.concatenate(pts)).max() + max(r, ep.robot_radius) + 0.4))


class SceneDrawer:
    """One matplotlib figure of an episode; ``draw(k)`` moves it to frame ``k``.

    Entities are discs to scale coloured by type, with the type's marker at the centre and their
    number (1…n over the present entities, slot order) beside them; goals are stars with the same
    number; the robot is a gold disc with its path so far and its goal as a large star."""

    def __init__(self, episode: Episode, *, figsize: tuple[float, float] = FRAME_SIZE_IN,
                 dpi: int = FRAME_DPI, label: str | None = None):
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Circle

        self.ep = ep = episode
        self.label = label
        self.fig = Figure(figsize=figsize, dpi=dpi)
        self.ax = ax = self.fig.add_axes((0.09, 0.085, 0.6, 0.83))
        lim = _extent(ep)
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.25, lw=0.6)
        self.index = np.flatnonzero(ep.present)
        small = 6.5
        self.discs, self.markers, self.labels = [], [], []
        for n, i in enumerate(self.index, start=1):
            color, marker, _ = TYPE_STYLE[EntityType(int(ep.entity_type[i]))]
            static = int(ep.entity_type[i]) == EntityType.OBSTACLE
            x, y = ep.entity_position[0, i]
            disc = Circle((x, y), ep.entity_radius[i], facecolor=color, alpha=0.55 if static else 0.3,
                          edgecolor=color, lw=1.2, zorder=2, hatch="//" if static else None)
            ax.add_patch(disc)
            self.discs.append(disc)
            self.markers.append(ax.plot([x], [y], marker=marker, color=color, ms=4, ls="none", zorder=3)[0])
            self.labels.append(ax.text(x, y + ep.entity_radius[i] + 0.08, str(n), fontsize=small, ha="center",
                                       va="bottom", color="0.1", zorder=5))
            if ep.entity_goal is not None and not static:
                gx, gy = ep.entity_goal[i]
                ax.plot([gx], [gy], marker="*", color=color, ms=8, mec="0.2", mew=0.4, ls="none", zorder=1)
                ax.text(gx + 0.12, gy + 0.12, str(n), fontsize=small - 1, color=color, zorder=1)
        gx, gy = ep.robot_goal
        ax.plot([gx], [gy], marker="*", color=ROBOT_COLOR, ms=18, mec=ROBOT_EDGE, mew=1.0, ls="none",
                zorder=4)
        self.path = ax.plot([], [], color="darkgoldenrod", lw=1.6, zorder=3)[0]
        x0, y0 = ep.robot_position[0]
        self.robot = Circle((x0, y0), ep.robot_radius, facecolor=ROBOT_COLOR, edgecolor=ROBOT_EDGE, lw=1.5,
                            zorder=6)
        ax.add_patch(self.robot)
        self.title = ax.set_title("")
        handles = [Line2D([], [], marker="o", color=ROBOT_COLOR, mec=ROBOT_EDGE, ms=10, ls="none",
                          label="robot")]
        for t in EntityType:
            color, marker, name = TYPE_STYLE[t]
            count = int(np.sum(ep.entity_type[self.index] == int(t)))
            handles.append(Line2D([], [], marker=marker, color=color, ms=7, ls="none",
                                  label=f"{name} ({count})"))
        handles += [
            Line2D([], [], marker="*", color=ROBOT_COLOR, mec=ROBOT_EDGE, ms=12, ls="none",
                   label="robot goal"),
            Line2D([], [], marker="*", color="0.6", mec="0.2", ms=9, ls="none", label="entity goal"),
            Line2D([], [], color="darkgoldenrod", lw=1.6, label="robot path"),
        ]
        self.fig.legend(handles=handles, loc="center left", bbox_to_anchor=(0.705, 0.5), frameon=False,
                        fontsize=9, title="discs to scale;\nnumbers pair entities\nwith their goals",
                        title_fontsize=8.5)

    def _status(self, k: int) -> str:
        ep = self.ep
        if k < ep.num_frames - 1 or ep.outcome == "running":
            return ""
        return f" — collision ({ep.collided_type})" if ep.outcome == "collision" else f" — {ep.outcome}"

    def draw(self, k: int) -> None:
        """Move every artist to frame ``k``."""
        ep = self.ep
        for disc, marker, label, i in zip(self.discs, self.markers, self.labels, self.index, strict=True):
            x, y = ep.entity_position[k, i]
            disc.set_center((x, y))
            marker.set_data([x], [y])
            label.set_position((x, y + ep.entity_radius[i] + 0.08))
        self.robot.set_center(tuple(ep.robot_position[k]))
        self.path.set_data(ep.robot_position[: k + 1, 0], ep.robot_position[: k + 1, 1])
        collided = ep.outcome == "collision" and k == ep.num_frames - 1
        self.robot.set_edgecolor("red" if collided else ROBOT_EDGE)
        parts = [self.label, f"scene {ep.scene_id}" if ep.scene_id is not None else None,
                 f"Time = {ep.time[k]:.2f} s"]
        self.title.set_text(", ".join(p for p in parts if p) + self._status(k))

    def to_array(self) -> np.ndarray:
        """The current figure as ``[H, W, 3]`` uint8 RGB."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        canvas = self.fig.canvas
        if not isinstance(canvas, FigureCanvasAgg):
            canvas = FigureCanvasAgg(self.fig)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def render_frames(episode: Episode, *, figsize: tuple[float, float] = FRAME_SIZE_IN, dpi: int = FRAME_DPI,
                  label: str | None = None) -> list[np.ndarray]:
    """Every frame of ``episode`` as ``[H, W, 3]`` uint8 RGB (800 × 640 px by default); ``label`` (e.g.
    the method) starts the title."""
    drawer = SceneDrawer(episode, figsize=figsize, dpi=dpi, label=label)
    frames = []
    for k in range(episode.num_frames):
        drawer.draw(k)
        frames.append(drawer.to_array())
    return frames


def save_snapshot(episode: Episode, t: float, path: str | Path, *, dpi: int = SNAPSHOT_DPI,
                  label: str | None = None) -> Path:
    """The frame nearest time ``t`` (s) as a PNG (1200 × 960 px at the default dpi)."""
    drawer = SceneDrawer(episode, dpi=dpi, label=label)
    drawer.draw(episode.frame_at(t))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    drawer.fig.savefig(path, dpi=dpi)
    return path


# ---------------------------------------------------------------------------------------------- videos
def write_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float) -> Path:
    """An endlessly looping GIF of ``frames`` at ``fps`` frames per second."""
    import imageio.v3 as iio

    path = Path(path)
    iio.imwrite(path, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
    return path


def write_mp4(frames: Sequence[np.ndarray], path: str | Path, fps: float) -> Path:
    """An H.264 MP4 (yuv420p) of ``frames`` via imageio-ffmpeg's bundled ffmpeg binary."""
    import imageio_ffmpeg

    path = Path(path)
    h, w = frames[0].shape[:2]
    writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                         macro_block_size=16, quality=7, ffmpeg_log_level="error")
    writer.send(None)
    try:
        for frame in frames:
            writer.send(np.ascontiguousarray(frame))
    finally:
        writer.close()
    return path


def log_episode_video(logger, frames: Sequence[np.ndarray], step: int, *, key: str = VIDEO_KEY,
                      fps: float = 4.0) -> None:
    """Log ``frames`` (``[H, W, 3]`` uint8) as a W&B video at ``<phase>/step = step`` (the phase of
    ``key``: ``val/step``, RL episodes); nothing for other loggers.

    The MP4 is encoded here (imageio-ffmpeg), so W&B needs no moviepy."""
    if logger is None or type(logger).__name__ != "WandbLogger" or not frames:
        return
    import wandb

    fd, tmp = tempfile.mkstemp(suffix=".mp4")
    os.close(fd)
    try:
        write_mp4(frames, tmp, fps)
        data = io.BytesIO(Path(tmp).read_bytes())
    finally:
        os.unlink(tmp)
    log_media(logger, key, wandb.Video(data, format="mp4", fps=int(round(fps))), step)


# ------------------------------------------------------------------------------------------------- CLI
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
    scene = parse_int("seed", options["seed"], minimum=0)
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
