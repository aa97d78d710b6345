"""The renderer's first pass as it was before issue 20 (every culled point min-stored into one
scratch slot), kept as the same-run baseline of ``bench/spatial_tools.py``. Not used by the
library."""

from __future__ import annotations

import numba
import numpy as np

_CHUNK = 4096


@numba.njit(cache=True, nogil=True, error_model="numpy")
def zbuffer_centers_before(
    xs: np.ndarray,
    ys: np.ndarray,
    zs: np.ndarray,
    params: np.ndarray,
    width: int,
    height: int,
    keys: np.ndarray,
) -> None:
    """Pass 1: smallest key per center pixel.

    Args:
        xs, ys, zs: world coordinates, ``(N,)`` float32 each.
        params: ``(17,)`` float32: world-to-camera rotation (row-major, 9), translation (3),
            fx, fy, cx, cy, near.
        keys: ``(height * width + 1,)`` int64 filled with ``EMPTY_KEY``; the last slot is
            scratch for culled points.
    """
    r00, r01, r02 = params[0], params[1], params[2]
    r10, r11, r12 = params[3], params[4], params[5]
    r20, r21, r22 = params[6], params[7], params[8]
    t0, t1, t2 = params[9], params[10], params[11]
    fx, fy, cx, cy, near = params[12], params[13], params[14], params[15], params[16]
    low = np.float32(-0.5)
    half = np.float32(0.5)
    one = np.float32(1.0)
    u_max = np.float32(width - 0.5)
    v_max = np.float32(height - 0.5)
    scratch = np.int32(height * width)
    row_stride = np.int32(width)
    pixels = np.empty(_CHUNK, np.int32)
    depths = np.empty(_CHUNK, np.float32)
    depth_bits = depths.view(np.int32)
    n = xs.shape[0]
    for start in range(0, n, _CHUNK):
        m = min(_CHUNK, n - start)
        # Branch-free so that LLVM vectorises it; NaN fails every comparison and is culled.
        for j in range(m):
            px = xs[start + j]
            py = ys[start + j]
            pz = zs[start + j]
            z = r20 * px + r21 * py + r22 * pz + t2
            inv_z = one / z
            u = fx * (r00 * px + r01 * py + r02 * pz + t0) * inv_z + cx
            v = fy * (r10 * px + r11 * py + r12 * pz + t1) * inv_z + cy
            keep = (z > near) & (u >= low) & (u < u_max) & (v >= low) & (v < v_max)
            col = np.int32(min(max(u + half, np.float32(0.0)), u_max))
            row = np.int32(min(max(v + half, np.float32(0.0)), v_max))
            pixels[j] = row * row_stride + col if keep else scratch
            depths[j] = z
        # An unconditional min-store: consecutive points often share a pixel, and a branch on
        # "is it nearer" would be mispredicted about half the time.
        for j in range(m):
            key = (np.int64(depth_bits[j]) << 32) | np.int64(start + j)
            p = pixels[j]
            keys[p] = min(key, keys[p])
