"""Numba kernels of the point renderer. Private: callers in ``render.py`` validate the inputs.

The splatting is done in two passes, which is exact and much faster than stamping a square per
point:

1. ``zbuffer_centers``: every point is projected to its *center pixel* and a one-pixel z-buffer
   keeps, per pixel, the nearest point (ties: the lower index). One random write per point.
2. ``splat_centers``: every occupied pixel stamps a square of the winner's splat size into the
   output buffers, again keeping the nearest (then lower-index) point.

For pixel p, a point covers p when p lies in the square around the point's center pixel; the
winner among all covering points is the minimum of the per-center-pixel winners, because a
point that loses its center pixel to a nearer one is covered by that nearer point's square
(splat sizes never grow with depth). The kernels are serial (``cache=True``, no ``parallel``):
on small machines a second thread is often busy, and one core already meets the budget.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, fastmath=False)
def zbuffer_centers(
    points: np.ndarray,
    w2c_rotation: np.ndarray,
    w2c_translation: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    near: float,
    depth: np.ndarray,
    index: np.ndarray,
) -> None:
    """Pass 1: nearest point per center pixel. ``depth`` (H, W) float32 = inf, ``index`` = -1."""
    height, width = depth.shape
    r00, r01, r02 = w2c_rotation[0, 0], w2c_rotation[0, 1], w2c_rotation[0, 2]
    r10, r11, r12 = w2c_rotation[1, 0], w2c_rotation[1, 1], w2c_rotation[1, 2]
    r20, r21, r22 = w2c_rotation[2, 0], w2c_rotation[2, 1], w2c_rotation[2, 2]
    t0, t1, t2 = w2c_translation[0], w2c_translation[1], w2c_translation[2]
    u_max = width - 0.5
    v_max = height - 0.5
    for i in range(points.shape[0]):
        px = np.float64(points[i, 0])
        py = np.float64(points[i, 1])
        pz = np.float64(points[i, 2])
        z = r20 * px + r21 * py + r22 * pz + t2
        if not z > near:  # also rejects NaN
            continue
        inv_z = 1.0 / z
        u = fx * (r00 * px + r01 * py + r02 * pz + t0) * inv_z + cx
        if not (u >= -0.5 and u < u_max):
            continue
        v = fy * (r10 * px + r11 * py + r12 * pz + t1) * inv_z + cy
        if not (v >= -0.5 and v < v_max):
            continue
        col = int(u + 0.5)
        row = int(v + 0.5)
        zf = np.float32(z)
        # Strictly nearer wins; equal depth keeps the earlier (lower-index) point.
        if zf < depth[row, col]:
            depth[row, col] = zf
            index[row, col] = i


@numba.njit(cache=True, nogil=True)
def splat_centers(
    center_depth: np.ndarray,
    center_index: np.ndarray,
    splat: int,
    world_size_focal: float,
    max_splat: int,
    out_depth: np.ndarray,
    out_index: np.ndarray,
) -> None:
    """Pass 2: stamp each occupied center pixel as a square.

    The side is ``splat`` pixels, or, when ``world_size_focal > 0``, ``round(world_size_focal /
    z)`` clamped to ``[splat, max_splat]`` (depth-dependent splats: a world-space point size).
    """
    height, width = center_depth.shape
    for row in range(height):
        for col in range(width):
            i = center_index[row, col]
            if i < 0:
                continue
            z = center_depth[row, col]
            side = splat
            if world_size_focal > 0.0:
                side = int(world_size_focal / z + 0.5)
                side = min(max(side, splat), max_splat)
            low = -(side // 2)
            high = side - 1 - side // 2
            r0 = max(row + low, 0)
            r1 = min(row + high, height - 1)
            c0 = max(col + low, 0)
            c1 = min(col + high, width - 1)
            for r in range(r0, r1 + 1):
                for c in range(c0, c1 + 1):
                    d = out_depth[r, c]
                    if z < d or (z == d and i < out_index[r, c]):
                        out_depth[r, c] = z
                        out_index[r, c] = i


@numba.njit(cache=True, nogil=True)
def gather_colors(
    index: np.ndarray, colors: np.ndarray, background: np.ndarray, image: np.ndarray
) -> None:
    """Fill ``image`` (H, W, 3) uint8 from the winning point of each pixel.

    A surface color equal to the background is moved by one level, so that background pixels
    are exactly the empty ones and cannot be mistaken for a surface.
    """
    height, width = index.shape
    b0, b1, b2 = background[0], background[1], background[2]
    for row in range(height):
        for col in range(width):
            i = index[row, col]
            if i < 0:
                image[row, col, 0] = b0
                image[row, col, 1] = b1
                image[row, col, 2] = b2
                continue
            c0, c1, c2 = colors[i, 0], colors[i, 1], colors[i, 2]
            if c0 == b0 and c1 == b1 and c2 == b2:
                c0 = c0 + 1 if c0 < 255 else c0 - 1
            image[row, col, 0] = c0
            image[row, col, 1] = c1
            image[row, col, 2] = c2


@numba.njit(cache=True, nogil=True)
def draw_segment(
    image: np.ndarray,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    color: np.ndarray,
    thickness: int,
) -> None:
    """Draw a line segment (pixel-center coordinates) clipped to the image, ``thickness`` px."""
    height, width = image.shape[0], image.shape[1]
    # Liang–Barsky clip against a margin around the image so long segments stay cheap.
    dx = x1 - x0
    dy = y1 - y0
    t_enter = 0.0
    t_exit = 1.0
    bounds = (
        (-dx, x0 + thickness),
        (dx, width - 1 + thickness - x0),
        (-dy, y0 + thickness),
        (dy, height - 1 + thickness - y0),
    )
    for p, q in bounds:
        if p == 0.0:
            if q < 0.0:
                return
            continue
        r = q / p
        if p < 0.0:
            t_enter = max(t_enter, r)
        else:
            t_exit = min(t_exit, r)
    if t_enter > t_exit:
        return
    ax = x0 + t_enter * dx
    ay = y0 + t_enter * dy
    bx = x0 + t_exit * dx
    by = y0 + t_exit * dy
    steps = int(max(abs(bx - ax), abs(by - ay))) + 1
    low = -(thickness // 2)
    high = thickness - 1 - thickness // 2
    for s in range(steps + 1):
        f = s / steps
        cx = int(np.floor(ax + f * (bx - ax) + 0.5))
        cy = int(np.floor(ay + f * (by - ay) + 0.5))
        for r in range(cy + low, cy + high + 1):
            if r < 0 or r >= height:
                continue
            for c in range(cx + low, cx + high + 1):
                if 0 <= c < width:
                    image[r, c, 0] = color[0]
                    image[r, c, 1] = color[1]
                    image[r, c, 2] = color[2]
