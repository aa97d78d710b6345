"""The official DA3 input rule (``InputProcessor``, ``upper_bound_resize``), with OpenCV's
resampling as the official code uses it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from think3d.errors import MissingDependencyError
from think3d.recon.da3.network import PATCH_SIZE
from think3d.recon.vit import IMAGENET_MEAN, IMAGENET_STD

__all__ = ["DA3_PROCESS_RES", "Placement", "da3_resize", "normalise"]

DA3_PROCESS_RES = 504


@dataclass(frozen=True)
class Placement:
    """How an input maps onto the network's image: ``x_net = scale_x * (x + 0.5) - 0.5 - crop_x``
    (pixel centres at integers), likewise for y."""

    scale_x: float
    scale_y: float
    crop_x: int = 0
    crop_y: int = 0

    def intrinsics_for_input(self, K: np.ndarray) -> np.ndarray:
        """The network image's ``K`` stated for the original input."""
        out = K.astype(np.float64).copy()
        out[0, 0], out[1, 1] = K[0, 0] / self.scale_x, K[1, 1] / self.scale_y
        out[0, 2] = (K[0, 2] + self.crop_x + 0.5) / self.scale_x - 0.5
        out[1, 2] = (K[1, 2] + self.crop_y + 0.5) / self.scale_y - 0.5
        return out


def _nearest_multiple(side: int) -> int:
    """The nearest multiple of 14, ties upward (and at least 14)."""
    return max(PATCH_SIZE, (side + PATCH_SIZE // 2) // PATCH_SIZE * PATCH_SIZE)


def da3_resize(
    images: Sequence[np.ndarray], process_res: int = DA3_PROCESS_RES
) -> tuple[np.ndarray, list[Placement]]:
    """Resize each RGB image so its longer side is ``process_res`` (INTER_AREA when shrinking,
    INTER_CUBIC when enlarging), move each side to the nearest multiple of 14 with a second
    small resize, then centre-crop every view to the smallest height and width if they differ.

    Returns:
        ``(N, H, W, 3)`` uint8 and, per view, where its pixels went.
    """
    try:
        import cv2
    except ImportError as exc:
        raise MissingDependencyError(
            "the da3 backend resizes with OpenCV: pip install 'think3d[recon]'"
        ) from exc
    resized, placements = [], []
    for image in images:
        height, width = image.shape[:2]
        scale = process_res / max(height, width)
        size = (round(width * scale), round(height * scale))
        method = cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC
        out = cv2.resize(image, size, interpolation=method) if size != (width, height) else image
        target = (_nearest_multiple(size[0]), _nearest_multiple(size[1]))
        if target != size:
            grows = target[0] > size[0] or target[1] > size[1]
            method = cv2.INTER_CUBIC if grows else cv2.INTER_AREA
            out = cv2.resize(out, target, interpolation=method)
        resized.append(np.ascontiguousarray(out))
        placements.append(Placement(target[0] / width, target[1] / height))
    heights, widths = {r.shape[0] for r in resized}, {r.shape[1] for r in resized}
    if len(heights) > 1 or len(widths) > 1:
        crop_h, crop_w = min(heights), min(widths)
        cropped = []
        for k, image in enumerate(resized):
            top, left = (image.shape[0] - crop_h) // 2, (image.shape[1] - crop_w) // 2
            cropped.append(image[top : top + crop_h, left : left + crop_w])
            scale = placements[k]
            placements[k] = Placement(scale.scale_x, scale.scale_y, left, top)
        resized = cropped
    return np.stack(resized), placements


def normalise(images: np.ndarray) -> np.ndarray:
    """``(N, H, W, 3)`` uint8 → ``(N, 3, H, W)`` float32, ImageNet-normalised."""
    x = images.astype(np.float32) / 255.0
    normalised = (x - np.asarray(IMAGENET_MEAN, np.float32)) / np.asarray(IMAGENET_STD, np.float32)
    return np.ascontiguousarray(normalised.transpose(0, 3, 1, 2))
