"""Earlier renderer kernels, kept as same-run baselines. Not used by the library.

* ``zbuffer_centers_before``: the first pass before issue 20 (every culled point min-stored
  into one scratch slot): ``bench/spatial_tools.py``.
* ``zbuffer_centers_before23``, ``min_filter_before23``, ``resolve_before23`` and
  ``render_before23``: the first pass, the splat filter, the resolve and the kernel pipeline
  of ``render._render`` when issue 23 was filed (commit bbcb95f: projection fused with the
  scatter in one loop, which LLVM did not vectorise; keys with a scratch slot past the image;
  a three-byte color gather): ``bench/render.py``.
"""

from __future__ import annotations

import numba
import numpy as np

_CHUNK = 4096
EMPTY_KEY = np.int64(np.iinfo(np.int64).max)
_INDEX_MASK = np.int64(0xFFFFFFFF)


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


@numba.njit(cache=True, nogil=True, error_model="numpy")
def zbuffer_centers_before23(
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
        # "is it nearer" would be mispredicted about half the time. Culled points are skipped
        # (a branch that is predictable: a render keeps most points, a window culls most; all
        # of them storing to the one scratch slot would chain every store on the last).
        for j in range(m):
            p = pixels[j]
            if p != scratch:
                key = (np.int64(depth_bits[j]) << 32) | np.int64(start + j)
                keys[p] = min(key, keys[p])


@numba.njit(cache=True, nogil=True)
def resolve_before23(
    keys: np.ndarray,
    colors: np.ndarray,
    background: np.ndarray,
    image: np.ndarray,
    depth: np.ndarray,
    index: np.ndarray,
) -> None:
    """Pass 4: keys (H, W) to ``image`` (H, W, 3) uint8, ``depth`` float32, ``index`` int32.

    A surface color equal to the background is moved by one level, so that background pixels
    are exactly the empty ones and cannot be mistaken for a surface.
    """
    height, width = keys.shape
    depth_bits = depth.view(np.int32)
    b0, b1, b2 = background[0], background[1], background[2]
    for row in range(height):
        for col in range(width):
            key = keys[row, col]
            if key == EMPTY_KEY:
                image[row, col, 0] = b0
                image[row, col, 1] = b1
                image[row, col, 2] = b2
                depth[row, col] = np.inf
                index[row, col] = -1
                continue
            i = np.int32(key & _INDEX_MASK)
            index[row, col] = i
            depth_bits[row, col] = np.int32(key >> 32)
            c0, c1, c2 = colors[i, 0], colors[i, 1], colors[i, 2]
            if c0 == b0 and c1 == b1 and c2 == b2:
                c0 = c0 + 1 if c0 < 255 else c0 - 1
            image[row, col, 0] = c0
            image[row, col, 1] = c1
            image[row, col, 2] = c2


@numba.njit(cache=True, nogil=True)
def min_filter_before23(keys: np.ndarray, out: np.ndarray, side: int, scratch: np.ndarray) -> None:
    """Pass 2: ``out`` = minimum of ``keys`` (H, W) over the splat square of ``side``.

    A point at pixel p covers ``p + [-(side // 2), side - 1 - side // 2]`` per axis, so pixel q
    takes the minimum over ``q - hi .. q - lo``. Rows first into ``scratch``, then columns.
    """
    height, width = keys.shape
    lo = -(side // 2)
    hi = side - 1 - side // 2
    for r in range(height):
        for c in range(width):
            best = EMPTY_KEY
            for d in range(-hi, -lo + 1):
                cc = c + d
                if 0 <= cc < width and keys[r, cc] < best:
                    best = keys[r, cc]
            scratch[r, c] = best
    for r in range(height):
        for c in range(width):
            out[r, c] = EMPTY_KEY
        for d in range(-hi, -lo + 1):
            rr = r + d
            if 0 <= rr < height:
                for c in range(width):
                    value = scratch[rr, c]
                    if value < out[r, c]:
                        out[r, c] = value


def render_before23(
    points_by_axis: np.ndarray,
    colors: np.ndarray,
    params: np.ndarray,
    width: int,
    height: int,
    splat: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``render._render`` at bbcb95f without depth-dependent splats: ``(image, depth, index)``.

    ``params`` are the first pass's 17 float32 scalars; ``colors`` ``(N, 3)`` uint8."""
    keys = np.full(height * width + 1, EMPTY_KEY, dtype=np.int64)
    xs, ys, zs = points_by_axis
    zbuffer_centers_before23(xs, ys, zs, params, width, height, keys)
    centers = keys[:-1].reshape(height, width)
    if splat == 1:
        splatted = centers.copy()
    else:
        splatted = np.empty_like(centers)
        min_filter_before23(centers, splatted, splat, np.empty_like(centers))
    image = np.empty((height, width, 3), dtype=np.uint8)
    depth = np.empty((height, width), dtype=np.float32)
    index = np.empty((height, width), dtype=np.int32)
    resolve_before23(splatted, colors, np.zeros(3, np.uint8), image, depth, index)
    return image, depth, index
