"""An episode drawn with matplotlib (imported when drawing): walls, entities to scale by type, goals,
the robot and its path, one figure moved frame by frame."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ebcadrl.sim.entities import EntityType
from ebcadrl.sim.reward import Outcome
from ebcadrl.viz.episode import Episode

# Per type: colour, centre marker, legend name.
TYPE_STYLE = {
    EntityType.ADULT: ("tab:blue", "o", "adult"),
    EntityType.BICYCLE: ("tab:green", "^", "bicycle"),
    EntityType.CHILD: ("tab:orange", "s", "child"),
    EntityType.OBSTACLE: ("0.35", "X", "static obstacle"),
}
ROBOT_COLOR, ROBOT_EDGE = "gold", "black"
WALL_COLOR = "0.25"
FRAME_SIZE_IN = (8.0, 6.4)  # at FRAME_DPI: 800 × 640 px, multiples of 16 for H.264
FRAME_DPI = 100
SNAPSHOT_DPI = 150


def _extent(ep: Episode) -> float:
    """Half-width of the drawn square, m: everything present (paths, goals, discs) plus a margin."""
    pts = [ep.robot_position.reshape(-1, 2), ep.robot_goal.reshape(-1, 2),
           ep.entity_position[:, ep.present].reshape(-1, 2)]
    if ep.entity_goal is not None:
        pts.append(ep.entity_goal[ep.present])
    if ep.wall_center is not None:
        pts += [ep.wall_center - ep.wall_half_size, ep.wall_center + ep.wall_half_size]
    r = float(ep.entity_radius[ep.present].max()) if ep.present.any() else ep.robot_radius
    return float(np.ceil(np.abs(np.concatenate(pts)).max() + max(r, ep.robot_radius) + 0.4))


class SceneDrawer:
    """One matplotlib figure of an episode; ``draw(k)`` moves it to frame ``k``.

    Entities are discs to scale coloured by type, with the type's marker at the centre and their
    number (1…n over the present entities, slot order) beside them; goals are stars with the same
    number; the robot is a gold disc with its path so far and its goal as a large star; walls are dark
    rectangles (their view discs, what the policy sees of them, are drawn as static obstacles)."""

    def __init__(self, episode: Episode, *, figsize: tuple[float, float] = FRAME_SIZE_IN,
                 dpi: int = FRAME_DPI, label: str | None = None):
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Circle, Rectangle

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
        walls = 0 if ep.wall_center is None else len(ep.wall_center)
        for w in range(walls):
            (cx, cy), (hx, hy) = ep.wall_center[w], ep.wall_half_size[w]
            ax.add_patch(Rectangle((cx - hx, cy - hy), 2 * hx, 2 * hy, facecolor=WALL_COLOR, alpha=0.8,
                                   edgecolor="black", lw=1.0, zorder=1.5))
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
        if walls:
            handles.append(Line2D([], [], marker="s", color=WALL_COLOR, ms=9, ls="none",
                                  label=f"wall ({walls})"))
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
        if k < ep.num_frames - 1 or ep.outcome == Outcome.RUNNING.label:
            return ""
        collided = ep.outcome == Outcome.COLLISION.label
        return f" — {ep.outcome} ({ep.collided_type})" if collided else f" — {ep.outcome}"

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
        collided = ep.outcome == Outcome.COLLISION.label and k == ep.num_frames - 1
        self.robot.set_edgecolor("red" if collided else ROBOT_EDGE)
        parts = [self.label, f"scene {ep.scene_id}" if ep.scene_id is not None else None,
                 f"Time = {ep.time[k]:.2f} s"]
        self.title.set_text(", ".join(p for p in parts if p) + self._status(k))

    def _canvas(self):
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        canvas = self.fig.canvas
        return canvas if isinstance(canvas, FigureCanvasAgg) else FigureCanvasAgg(self.fig)

    def to_array(self) -> np.ndarray:
        """The current figure as ``[H, W, 3]`` uint8 RGB."""
        canvas = self._canvas()
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def _front(self) -> list:
        """The axes' artists drawn at or above the lowest one that moves, in the order ``Axes.draw``
        draws them (by z-order, stably): what each frame redraws."""
        moving = [*self.discs, *self.markers, *self.labels, self.robot, self.path, self.title]
        lowest = min(a.get_zorder() for a in moving)
        children = [a for a in self.ax.get_children() if a is not self.ax.patch and a.get_zorder() >= lowest]
        return sorted(children, key=lambda a: a.get_zorder())

    def frames(self) -> Iterator[np.ndarray]:
        """Every frame as ``[H, W, 3]`` uint8 RGB: the pixels of ``draw(k)`` and ``to_array()``, but what
        lies under everything that moves (grid, ticks, walls, the entities' goals, legend) is drawn once
        and copied back under each frame, which then draws only the artists from the lowest moving one
        up."""
        canvas, front = self._canvas(), self._front()
        for artist in front:
            artist.set_animated(True)
        try:
            canvas.draw()
            background = canvas.copy_from_bbox(self.fig.bbox)
            for k in range(self.ep.num_frames):
                self.draw(k)
                canvas.restore_region(background)
                for artist in front:
                    self.ax.draw_artist(artist)
                yield np.asarray(canvas.buffer_rgba())[..., :3].copy()
        finally:
            for artist in front:
                artist.set_animated(False)


def render_frames(episode: Episode, *, figsize: tuple[float, float] = FRAME_SIZE_IN, dpi: int = FRAME_DPI,
                  label: str | None = None) -> list[np.ndarray]:
    """Every frame of ``episode`` as ``[H, W, 3]`` uint8 RGB (800 × 640 px by default); ``label`` (e.g.
    the method) starts the title."""
    return list(SceneDrawer(episode, figsize=figsize, dpi=dpi, label=label).frames())


def save_snapshot(episode: Episode, t: float, path: str | Path, *, dpi: int = SNAPSHOT_DPI,
                  label: str | None = None) -> Path:
    """The frame nearest time ``t`` (s) as a PNG (1200 × 960 px at the default dpi)."""
    drawer = SceneDrawer(episode, dpi=dpi, label=label)
    drawer.draw(episode.frame_at(t))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    drawer.fig.savefig(path, dpi=dpi)
    return path
