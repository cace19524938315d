"""Video files of frames: MP4 (H.264 through imageio's ffmpeg) or GIF (Pillow), by the file's suffix.

A video is written to a temporary file beside its path and renamed when complete, so an interrupted
write leaves no half file under the name; a file that exists is replaced only with `overwrite`
(`check_path` says so before any work is done).
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from PIL import Image

FORMATS = (".mp4", ".gif")


class VideoError(ValueError):
    """A video path that cannot be written (exists, wrong suffix)."""


def check_path(path: Path, overwrite: bool) -> None:
    if path.suffix.lower() not in FORMATS:
        raise VideoError(f"{path}: a video is an .mp4 or a .gif file")
    if path.exists() and not overwrite:
        raise VideoError(f"{path} already exists; give another path or pass --overwrite")


def gif_bytes(frames: Iterable[np.ndarray], fps: float) -> bytes:
    images = [Image.fromarray(f) for f in frames]
    if not images:
        raise VideoError("no frames to write")
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    return buffer.getvalue()


def _write_mp4(path: Path, frames: Iterable[np.ndarray], fps: float) -> int:
    import imageio.v2 as imageio

    count = 0
    # macro_block_size 2: even sizes go through unchanged (H.264 in yuv420p needs no more)
    with imageio.get_writer(path, format="FFMPEG", fps=fps, codec="libx264", pixelformat="yuv420p", quality=7,
                            macro_block_size=2, ffmpeg_log_level="error") as writer:
        for frame in frames:
            writer.append_data(frame)
            count += 1
    if not count:
        raise VideoError("no frames to write")
    return count


def write(path: str | Path, frames: Iterable[np.ndarray], fps: float, overwrite: bool = False) -> Path:
    """Write the frames (height, width, 3) uint8 at `fps` to `path` (.mp4 or .gif)."""
    path = Path(path)
    check_path(path, overwrite)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        if path.suffix.lower() == ".gif":
            tmp.write_bytes(gif_bytes(frames, fps))
        else:
            _write_mp4(tmp, frames, fps)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path

