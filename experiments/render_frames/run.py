"""Times ``render_frames`` (what never moves drawn once, the rest over it) against whole redraws of the
same figure, on one full-scene episode (the paper's crowd, the ORCA robot), and checks the pixels agree.

    python experiments/render_frames/run.py [--rounds 2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ebcadrl.runtime import cpu_model
from ebcadrl.training.builders import make_env
from ebcadrl.training.policy_sources import resolve_source
from ebcadrl.viz.drawing import SceneDrawer, render_frames
from ebcadrl.viz.episode import record_episode


def whole_redraws(episode) -> list[np.ndarray]:
    """Every frame drawn from scratch: the figure moved to frame k, then drawn whole."""
    drawer, frames = SceneDrawer(episode), []
    for k in range(episode.num_frames):
        drawer.draw(k)
        frames.append(drawer.to_array())
    return frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    source = resolve_source({"policy": "orca"}, ["+experiment=eb_cadrl"])
    env = make_env(source.cfg, split="test", num_envs=1, action_mode="velocity")
    episode = record_episode(env, source.make_policy(env), 0)
    render_frames(episode)  # fonts and matplotlib's caches warm
    n = episode.num_frames
    print(f"{cpu_model()}: test scene 0, {n} frames, {int(episode.present.sum())} entities")
    for _ in range(args.rounds):
        start = time.perf_counter()
        kept = render_frames(episode)
        t_kept = time.perf_counter() - start
        start = time.perf_counter()
        whole = whole_redraws(episode)
        t_whole = time.perf_counter() - start
        same = all(np.array_equal(a, b) for a, b in zip(kept, whole, strict=True))
        print(f"render_frames {1e3 * t_kept / n:.1f} ms/frame, whole redraws {1e3 * t_whole / n:.1f} "
              f"ms/frame ({t_whole / t_kept:.2f}x), same pixels: {same}")


if __name__ == "__main__":
    main()
