"""A slow, obviously-correct NumPy renderer that the numba kernels must match pixel for pixel.

It splats every point directly (no two-pass trick): each point covers the square of its own
side around its center pixel, and each pixel keeps the covering point with the smallest
(depth, index). The float arithmetic follows the kernel's expression order so that rounding
agrees bit for bit.
"""

from __future__ import annotations

import numpy as np

from think3d.scene import Camera


def reference_render(
    points: np.ndarray,
    colors: np.ndarray,
    camera: Camera,
    *,
    splat: int = 1,
    point_size: float = 0.0,
    max_splat: int = 9,
    near: float = 1e-6,
    background: tuple[int, int, int] = (0, 0, 0),
) -> tuple[np.ndarray, np.ndarray]:
    """Returns ``(image (H, W, 3) uint8, index (H, W) int32)``."""
    height, width = camera.height, camera.width
    # The kernel's float32 parameters and expression order, so rounding agrees bit for bit.
    rotation = camera.R.T
    params = np.concatenate(
        [
            rotation.ravel(),
            -rotation @ camera.t,
            [camera.K[0, 0], camera.K[1, 1], camera.K[0, 2], camera.K[1, 2], near],
        ]
    ).astype(np.float32)
    r = params[:9].reshape(3, 3)
    t = params[9:12]
    fx, fy, cx, cy, near32 = params[12:]
    p = np.asarray(points, dtype=np.float32)
    px, py, pz = p[:, 0], p[:, 1], p[:, 2]
    z = r[2, 0] * px + r[2, 1] * py + r[2, 2] * pz + t[2]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv_z = np.float32(1.0) / z
        u = fx * (r[0, 0] * px + r[0, 1] * py + r[0, 2] * pz + t[0]) * inv_z + cx
        v = fy * (r[1, 0] * px + r[1, 1] * py + r[1, 2] * pz + t[1]) * inv_z + cy
    half = np.float32(0.5)
    keep = (
        (z > near32)
        & (u >= -half)
        & (u < np.float32(width - 0.5))
        & (v >= -half)
        & (v < np.float32(height - 0.5))
    )
    index = np.nonzero(keep)[0]
    col = (u[keep] + half).astype(np.int64)
    row = (v[keep] + half).astype(np.int64)
    depth = z[keep]
    if point_size > 0:
        size_focal = point_size * max(camera.K[0, 0], camera.K[1, 1])
        side = (size_focal / depth.astype(np.float64) + 0.5).astype(np.int64)
        side = np.clip(side, splat, max_splat)
    else:
        side = np.full(len(index), splat)
    pixel_ids, depths, indices = [], [], []
    for dy in range(-(max_splat // 2) - 1, max_splat // 2 + 2):
        for dx in range(-(max_splat // 2) - 1, max_splat // 2 + 2):
            inside = (dy >= -(side // 2)) & (dy <= side - 1 - side // 2)
            inside &= (dx >= -(side // 2)) & (dx <= side - 1 - side // 2)
            r, c = row + dy, col + dx
            inside &= (r >= 0) & (r < height) & (c >= 0) & (c < width)
            pixel_ids.append((r * width + c)[inside])
            depths.append(depth[inside])
            indices.append(index[inside])
    pixel_ids = np.concatenate(pixel_ids)
    depths = np.concatenate(depths)
    indices = np.concatenate(indices)
    order = np.lexsort((indices, depths, pixel_ids))
    first = np.ones(len(order), dtype=bool)
    first[1:] = pixel_ids[order][1:] != pixel_ids[order][:-1]
    winners = order[first]
    out_index = np.full(height * width, -1, dtype=np.int32)
    out_index[pixel_ids[winners]] = indices[winners]
    out_index = out_index.reshape(height, width)
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = background
    covered = out_index >= 0
    shown = colors[out_index[covered]].copy()
    same = (shown == np.asarray(background, dtype=np.uint8)).all(axis=1)
    shown[same, 0] = np.where(shown[same, 0] < 255, shown[same, 0] + 1, shown[same, 0] - 1)
    image[covered] = shown
    return image, out_index
