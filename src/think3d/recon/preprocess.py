"""The official Pi3 resize rule (inputs are loaded by :mod:`think3d.images`)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from PIL import Image

__all__ = ["PIXEL_LIMIT", "pi3_resize", "pi3_target_size"]

PIXEL_LIMIT = 255_000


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
