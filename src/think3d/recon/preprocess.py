"""Input images for reconstruction: loading (RGB), video frame sampling, the Pi3 resize rule."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from think3d.errors import InvalidInputError, MissingDependencyError
from think3d.images import load_image

__all__ = [
    "PIXEL_LIMIT",
    "ImageInput",
    "load_images",
    "pi3_resize",
    "pi3_target_size",
    "sample_video_frames",
]

PIXEL_LIMIT = 255_000
ImageInput = str | os.PathLike[str] | Image.Image | np.ndarray


def load_images(images: Sequence[ImageInput]) -> list[np.ndarray]:
    """Load every input as ``(H, W, 3)`` uint8 RGB (paths, PIL images or arrays; never BGR)."""
    if isinstance(images, str | os.PathLike | np.ndarray | Image.Image):
        raise InvalidInputError("images: expected a sequence of images, got a single image")
    loaded = [load_image(image) for image in images]
    if not loaded:
        raise InvalidInputError("images: at least one image is needed")
    return loaded


def pi3_target_size(width: int, height: int, patch: int = 14) -> tuple[int, int]:
    """The official Pi3 size rule: at most 255,000 pixels, both sides multiples of 14.

    ``s = sqrt(255000 / (W H))``; ``k = round(W s / 14)``, ``m = round(H s / 14)``; while
    ``14k · 14m`` exceeds the limit, drop one patch from the side whose share is too large.
    Small images are scaled up. Examples: 640x480 → 574x434, 1920x1080 → 672x378.
    """
    scale = math.sqrt(PIXEL_LIMIT / (width * height))
    cols, rows = round(width * scale / patch), round(height * scale / patch)
    while (patch * cols) * (patch * rows) > PIXEL_LIMIT:
        if cols / rows > width / height:
            cols -= 1
        else:
            rows -= 1
    return max(1, cols) * patch, max(1, rows) * patch


def pi3_resize(images: Sequence[np.ndarray]) -> np.ndarray:
    """Resize every image to the size computed from the *first* one (LANCZOS, no crop).

    Returns:
        ``(N, H, W, 3)`` uint8 RGB.
    """
    first = images[0]
    width, height = pi3_target_size(first.shape[1], first.shape[0])
    resized = [
        np.asarray(Image.fromarray(image).resize((width, height), Image.Resampling.LANCZOS))
        for image in images
    ]
    return np.stack(resized)


def sample_video_frames(path: str | os.PathLike[str], count: int = 7) -> list[np.ndarray]:
    """``count`` frames spread uniformly over a video, including its first and last frame.

    Frame indices are ``round(linspace(0, total - 1, count))``; a video with fewer frames gives
    each frame once. Frames are decoded as RGB.
    """
    if count < 1:
        raise InvalidInputError(f"frames: must be ≥ 1, got {count}")
    try:
        import av
    except ImportError as exc:
        raise MissingDependencyError(
            "reading videos needs PyAV: pip install 'think3d[recon]'"
        ) from exc
    path = Path(path)
    if not path.is_file():
        raise InvalidInputError(f"{path}: no such video file")
    try:
        with av.open(str(path)) as container:
            total = sum(1 for packet in container.demux(video=0) if packet.size)
        if total == 0:
            raise InvalidInputError(f"{path}: the video has no frames")
        wanted = sorted(set(np.round(np.linspace(0, total - 1, count)).astype(int).tolist()))
        frames: list[np.ndarray] = []
        with av.open(str(path)) as container:
            for index, frame in enumerate(container.decode(video=0)):
                if index == wanted[len(frames)]:
                    frames.append(frame.to_ndarray(format="rgb24"))
                    if len(frames) == len(wanted):
                        break
    except av.error.FFmpegError as exc:
        raise InvalidInputError(f"{path}: not a readable video ({exc})") from exc
    if len(frames) < len(wanted):  # fewer decodable frames than packets: take the last ones
        raise InvalidInputError(f"{path}: decoded {len(frames)} of {len(wanted)} frames")
    return frames
