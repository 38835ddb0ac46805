"""Frames (``[H, W, 3]`` uint8 RGB) as a looping GIF or an H.264 MP4."""

from __future__ import annotations

import errno
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def write_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float) -> Path:
    """An endlessly looping GIF of ``frames`` at ``fps`` frames per second."""
    import imageio.v3 as iio

    path = Path(path)
    # encoded in memory: imageio writing to a path it cannot open prints a second traceback on its way out
    gif = iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
    path.write_bytes(gif)
    return path


def write_mp4(frames: Sequence[np.ndarray], path: str | Path, fps: float) -> Path:
    """An H.264 MP4 (yuv420p) of ``frames`` via imageio-ffmpeg's bundled ffmpeg binary; ``OSError`` naming
    ``path`` when it cannot be written."""
    import imageio_ffmpeg

    path = Path(path)
    # opened here first: ffmpeg's own failure reaches us as a broken pipe, or not at all (imageio-ffmpeg
    # does not check its exit status)
    path.write_bytes(b"")
    h, w = frames[0].shape[:2]
    writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                         macro_block_size=16, quality=7, ffmpeg_log_level="error")
    writer.send(None)
    try:
        for frame in frames:
            writer.send(np.ascontiguousarray(frame))
    finally:
        writer.close()
    if path.stat().st_size == 0:
        raise OSError(errno.EIO, "ffmpeg wrote no video", str(path))
    return path
