"""Numba kernels of the point renderer. Private: callers in ``render.py`` validate the inputs
(and pass C-contiguous arrays: ``think3d._aot`` compiles these same functions ahead of time,
and the compiled module does not check layouts).

Each pixel holds one int64 *key*, ``(float32 bits of depth) << 32 | point index``
(``think3d._keys``). Depths are positive, so their bit patterns order like the numbers, and
the smallest key is the nearest point, ties going to the lower index: one compare and one
store per test. The splatting runs in passes that are exact and much faster than stamping a
square per point:

1. ``zbuffer_centers``: every point is projected to its *center pixel* and a one-pixel z-buffer
   keeps the smallest key. Points come in chunks: a branch-free loop of its own projects a
   chunk (float32, structure-of-arrays input; LLVM vectorises it), then a scalar loop
   scatters it, skipping culled points. A share of the cloud starts at ``first_index``, so
   threads can fill buffers of their own that merge by an element-wise minimum.
2. ``min_filter_rows`` / ``min_filter_columns``: a square splat of fixed side is a separable
   minimum filter of the keys, by row ranges (threads split the rows).
3. ``stamp_larger``: depth-dependent splats: pixels whose side exceeds the fixed one stamp
   their larger square.
4. ``resolve``: keys become depth, index and color (packed uint32 colors).

For pixel p, a point covers p when p lies in the square around the point's center pixel; the
winner among all covering points is the minimum of the per-center-pixel winners, because a
point that loses its center pixel to a nearer one is covered by that nearer point's square
(splat sizes never grow with depth, and squares of growing side are nested). The kernels are
serial and release the GIL (``nogil``); ``render.py`` runs them on several threads when asked.
"""

from __future__ import annotations

import numba
import numpy as np

from think3d._keys import EMPTY_KEY
from think3d._keys import INDEX_MASK as _INDEX_MASK

_CHUNK = 4096
_INF_BITS = np.int32(0x7F800000)  # float32 +inf: the depth of an empty pixel


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _project_chunk(
    xs: np.ndarray,
    ys: np.ndarray,
    zs: np.ndarray,
    params: np.ndarray,
    width: int,
    height: int,
    pixels: np.ndarray,
    depths: np.ndarray,
) -> None:
    """Center pixel (``row * width + col``, -1 when culled) and depth of each point of a chunk.

    A loop of its own over slices, without branches: that is what LLVM vectorises (fused with
    the scatter below in one loop body, it was not, and projection took twice the time)."""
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
    culled = np.int32(-1)
    row_stride = np.int32(width)
    for j in range(xs.shape[0]):
        px = xs[j]
        py = ys[j]
        pz = zs[j]
        z = r20 * px + r21 * py + r22 * pz + t2
        inv_z = one / z
        u = fx * (r00 * px + r01 * py + r02 * pz + t0) * inv_z + cx
        v = fy * (r10 * px + r11 * py + r12 * pz + t1) * inv_z + cy
        # NaN fails every comparison and is culled.
        keep = (z > near) & (u >= low) & (u < u_max) & (v >= low) & (v < v_max)
        col = np.int32(min(max(u + half, np.float32(0.0)), u_max))
        row = np.int32(min(max(v + half, np.float32(0.0)), v_max))
        pixels[j] = row * row_stride + col if keep else culled
        depths[j] = z


@numba.njit(cache=True, nogil=True, error_model="numpy")
def zbuffer_centers(
    xs: np.ndarray,
    ys: np.ndarray,
    zs: np.ndarray,
    params: np.ndarray,
    width: int,
    height: int,
    first_index: int,
    keys: np.ndarray,
) -> None:
    """Pass 1: smallest key per center pixel.

    Args:
        xs, ys, zs: world coordinates, ``(N,)`` float32 each.
        params: ``(17,)`` float32: world-to-camera rotation (row-major, 9), translation (3),
            fx, fy, cx, cy, near.
        first_index: the index of ``xs[0]`` in the cloud (a thread's share starts there).
        keys: ``(height * width,)`` int64, filled with ``EMPTY_KEY`` or holding earlier keys.
    """
    pixels = np.empty(_CHUNK, np.int32)
    depths = np.empty(_CHUNK, np.float32)
    depth_bits = depths.view(np.int32)
    n = xs.shape[0]
    for start in range(0, n, _CHUNK):
        stop = min(start + _CHUNK, n)
        m = stop - start
        _project_chunk(
            xs[start:stop], ys[start:stop], zs[start:stop], params, width, height,
            pixels[:m], depths[:m],
        )  # fmt: skip
        # An unconditional min-store: consecutive points often share a pixel, and a branch on
        # "is it nearer" would be mispredicted about half the time. Culled points are skipped
        # (a predictable branch: a render keeps most points, a window culls most).
        offset = np.int64(first_index + start)
        for j in range(m):
            p = pixels[j]
            if p >= 0:
                key = (np.int64(depth_bits[j]) << 32) | (offset + j)
                keys[p] = min(key, keys[p])


@numba.njit(cache=True, nogil=True)
def min_filter_rows(
    keys: np.ndarray, scratch: np.ndarray, side: int, first_row: int, stop_row: int
) -> None:
    """Pass 2a, rows ``first_row:stop_row``: ``scratch`` = minimum of ``keys`` (H, W) along
    each row over the splat's extent.

    A point at pixel p covers ``p + [-(side // 2), side - 1 - side // 2]`` per axis, so pixel q
    takes the minimum over ``q - hi .. q - lo``; a square splat is this pass, then 2b.
    """
    width = keys.shape[1]
    lo = -(side // 2)
    hi = side - 1 - side // 2
    # One shifted minimum per offset, over the columns where it stays inside the row: inner
    # loops without bounds tests or branches, which LLVM vectorises.
    for r in range(first_row, stop_row):
        for c in range(width):
            scratch[r, c] = EMPTY_KEY
        for d in range(-hi, -lo + 1):
            for c in range(max(0, -d), min(width, width - d)):
                scratch[r, c] = min(scratch[r, c], keys[r, c + d])


@numba.njit(cache=True, nogil=True)
def min_filter_columns(
    scratch: np.ndarray, out: np.ndarray, side: int, first_row: int, stop_row: int
) -> None:
    """Pass 2b, output rows ``first_row:stop_row``: ``out`` = minimum of ``scratch`` (all of
    pass 2a's rows) along each column over the splat's extent."""
    height, width = scratch.shape
    lo = -(side // 2)
    hi = side - 1 - side // 2
    for r in range(first_row, stop_row):
        for c in range(width):
            out[r, c] = EMPTY_KEY
        for d in range(-hi, -lo + 1):
            rr = r + d
            if 0 <= rr < height:
                for c in range(width):
                    out[r, c] = min(out[r, c], scratch[rr, c])


@numba.njit(cache=True, nogil=True)
def stamp_larger(
    centers: np.ndarray, out: np.ndarray, splat: int, size_focal: float, max_splat: int
) -> None:
    """Pass 3: where ``round(size_focal / z)`` (clamped to ``max_splat``) exceeds ``splat``,
    stamp the center pixel's key over its larger square in ``out``."""
    height, width = centers.shape
    depth_bits = np.empty(1, np.int32)
    depth = depth_bits.view(np.float32)
    # Only depths below size_focal / (splat + 0.5) can exceed the fixed side; comparing keys
    # against that depth (with a little slack) skips the division for all other pixels.
    depth[0] = np.float32(size_focal / (splat + 0.5) * (1.0 + 1e-5))
    threshold = (np.int64(depth_bits[0]) + 1) << 32
    for row in range(height):
        for col in range(width):
            key = centers[row, col]
            if key >= threshold:  # far, or EMPTY_KEY
                continue
            depth_bits[0] = np.int32(key >> 32)
            side = min(int(size_focal / depth[0] + 0.5), max_splat)
            if side <= splat:
                continue
            low = -(side // 2)
            high = side - 1 - side // 2
            for r in range(max(row + low, 0), min(row + high, height - 1) + 1):
                for c in range(max(col + low, 0), min(col + high, width - 1) + 1):
                    if key < out[r, c]:
                        out[r, c] = key


@numba.njit(cache=True, nogil=True)
def resolve(
    keys: np.ndarray,
    colors: np.ndarray,
    background: np.uint32,
    image: np.ndarray,
    depth: np.ndarray,
    index: np.ndarray,
) -> None:
    """Pass 4: keys ``(P,)`` to ``image`` ``(P, 3)`` uint8, ``depth`` float32, ``index`` int32
    (``P`` pixels, any shape flattened).

    ``colors`` are packed ``(N,)`` uint32 ``r | g << 8 | b << 16`` (``scene.pack_rgb``), one
    load per pixel where a gather of three bytes from a cold array cost a third more. A surface
    color equal to the background is moved by one level in red, so that background pixels are
    exactly the empty ones and cannot be mistaken for a surface.
    """
    depth_bits = depth.view(np.int32)
    # Depth and index first, without branches (vectorised); then the color gather.
    for p in range(keys.shape[0]):
        key = keys[p]
        empty = key == EMPTY_KEY
        index[p] = np.int32(-1) if empty else np.int32(key & _INDEX_MASK)
        depth_bits[p] = _INF_BITS if empty else np.int32(key >> 32)
    red = background & np.uint32(0xFF)
    moved = (background & np.uint32(0xFFFF00)) | (
        red + np.uint32(1) if red < 255 else red - np.uint32(1)
    )
    for p in range(keys.shape[0]):
        i = index[p]
        if i < 0:
            color = background
        else:
            color = colors[i]
            if color == background:
                color = moved
        image[p, 0] = color & np.uint32(0xFF)
        image[p, 1] = (color >> np.uint32(8)) & np.uint32(0xFF)
        image[p, 2] = (color >> np.uint32(16)) & np.uint32(0xFF)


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


@numba.njit(cache=True, nogil=True)
def draw_segments(
    image: np.ndarray, segments: np.ndarray, colors: np.ndarray, thicknesses: np.ndarray
) -> None:
    """``draw_segment`` for each row of ``segments`` ``(E, 4)`` (x0, y0, x1, y1), in order,
    with ``colors`` ``(E, 3)`` uint8 and ``thicknesses`` ``(E,)``: one call for a frame's
    glyphs (a kernel call from Python costs about as much as drawing a short line)."""
    for e in range(segments.shape[0]):
        draw_segment(
            image, segments[e, 0], segments[e, 1], segments[e, 2], segments[e, 3], colors[e],
            thicknesses[e],
        )  # fmt: skip
