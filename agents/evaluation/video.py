"""MP4 export of rendered episodes with OpenCV (TorchRL's video path needs FFmpeg libraries)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

MP4_FOURCC = "mp4v"


def write_mp4(frames: ArrayLike, path: str | Path, fps: float = 10.0) -> Path:
    """Write RGB frames to an MP4 file with ``cv2.VideoWriter`` (codec ``mp4v``).

    Args:
        frames: RGB frames, shape ``(T, H, W, 3)``, dtype ``uint8``, ``T >= 1``.
        path: Output file ending in ``.mp4``; parent folders are created.
        fps: Frames per second (the task's control rate plays in real time).

    Returns:
        The path written.

    Raises:
        TypeError: If ``frames`` is not ``uint8``.
        ValueError: On a wrong shape, an empty clip, a bad ``fps`` or a non-``.mp4`` path.
        RuntimeError: If OpenCV cannot open the writer or writes nothing.
    """
    import cv2

    array = np.asarray(frames)
    if array.dtype != np.uint8:
        raise TypeError(f"frames must be uint8 RGB images, got dtype {array.dtype}")
    if array.ndim != 4 or array.shape[-1] != 3 or array.shape[0] < 1:
        raise ValueError(f"frames must have shape (T, H, W, 3) with T >= 1, got {array.shape}")
    if (
        isinstance(fps, bool)
        or not isinstance(fps, (int, float))
        or not math.isfinite(fps)
        or fps <= 0
    ):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    path = Path(path)
    if path.suffix.lower() != ".mp4":
        raise ValueError(f"path must end in .mp4, got {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    height, width = array.shape[1:3]
    writer = cv2.VideoWriter(
        str(path), cv2.VideoWriter_fourcc(*MP4_FOURCC), float(fps), (width, height)
    )
    if not writer.isOpened():
        raise RuntimeError(
            f"cv2.VideoWriter could not open {path} "
            f"(codec {MP4_FOURCC}, {width}x{height} at {fps} fps)"
        )
    try:
        for frame in array:
            writer.write(np.ascontiguousarray(frame[..., ::-1]))  # OpenCV expects BGR
    finally:
        writer.release()
    if not path.is_file() or path.stat().st_size == 0:
        raise RuntimeError(f"cv2.VideoWriter wrote no data to {path}")
    return path
