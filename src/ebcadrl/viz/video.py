"""Frames (``[H, W, 3]`` uint8 RGB) as a looping GIF or an H.264 MP4."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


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
