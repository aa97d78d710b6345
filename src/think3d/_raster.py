"""The rasteriser: the kernels' passes over a cloud (z-buffer of point centers, splat filter,
depth-dependent stamps, resolve to image, depth and index), split between threads of one
process-wide pool for large clouds, with the memory of recent renders recycled; and
:func:`index_window`, the first pass alone on a pixel window.

The rules it keeps (nearest point wins, equal depth: the lower index; the same result at any
thread count) are :mod:`think3d.render`'s; this module is how they are computed fast.
"""

from __future__ import annotations

import functools
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from think3d._aot import kernels
from think3d._keys import EMPTY_KEY, INDEX_MASK
from think3d.errors import InvalidInputError
from think3d.scene import Camera, pack_rgb
from think3d.threads import current_threads

__all__ = ["index_window", "rasterize"]


_workspaces = threading.local()


def _workspace(height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Key buffers reused between renders of one size in one thread: the center keys, the
    splatted keys and the filter's scratch, ``(height, width)`` int64 each.

    Fresh multi-megabyte arrays cost page faults on every render (about a millisecond at
    512²); results never alias these buffers.
    """
    cached = getattr(_workspaces, "buffers", None)
    if cached is None or cached[0].shape != (height, width):
        cached = tuple(np.empty((height, width), np.int64) for _ in range(3))
        _workspaces.buffers = cached
    return cached


def _output_block(size: int) -> np.ndarray:
    """``size`` bytes for a render's image, depth and index, in one block.

    Fresh multi-megabyte memory costs a page fault per 4 KiB on first write (≈ 0.6 ms at 512²,
    more than the resolve itself). So a thread keeps the blocks of its last few renders and
    hands one out again once nothing refers to it any more: every array of a result holds a
    reference to its block, so a block whose only reference is this list is free.
    """
    if not _COUNTED_REFERENCES:
        return np.empty(size, dtype=np.uint8)
    blocks: list[np.ndarray] = getattr(_workspaces, "outputs", [])
    _workspaces.outputs = blocks
    for block in blocks:
        # One reference from the list, one from the loop variable, one from getrefcount.
        if block.size == size and sys.getrefcount(block) == 3:
            return block
    block = np.empty(size, dtype=np.uint8)
    blocks.append(block)
    del blocks[:-_KEPT_OUTPUTS]
    return block


_KEPT_OUTPUTS = 4
# Reference counts tell "free" only on CPython with the GIL (free-threaded builds defer counts).
_COUNTED_REFERENCES = (
    sys.implementation.name == "cpython" and getattr(sys, "_is_gil_enabled", lambda: True)()
)


def _first_pass_params(camera: Camera, near: float, left: int = 0, top: int = 0) -> np.ndarray:
    """The first pass's 17 float32 scalars (world-to-camera rotation and translation, fx, fy,
    cx, cy, near), read from registers instead of three arrays per point; ``left``/``top``
    move the principal point to a window's corner."""
    w2c_rotation = camera.R.T
    return np.concatenate(
        [
            w2c_rotation.ravel(),
            -w2c_rotation @ camera.t,
            [camera.K[0, 0], camera.K[1, 1], camera.K[0, 2] - left, camera.K[1, 2] - top, near],
        ]
    ).astype(np.float32)


# Below this many points per extra thread, handing work to a thread costs more than it saves.
_POINTS_PER_THREAD = 500_000
_pool_lock = threading.Lock()
_pools: dict[int, Any] = {}  # workers → ThreadPoolExecutor


def _thread_pool(workers: int) -> Any:
    """A process-wide ``ThreadPoolExecutor`` of ``workers`` threads, one per count and never
    shut down (a render on another thread may be using it); imported here, not at start-up
    (10 ms that a one-thread process never needs)."""
    from concurrent.futures import ThreadPoolExecutor

    with _pool_lock:
        if workers not in _pools:
            _pools[workers] = ThreadPoolExecutor(workers, thread_name_prefix="think3d-render")
        return _pools[workers]


def _in_parallel(tasks: Sequence[Callable[[], None]]) -> None:
    """Run ``tasks`` at once: the first on this thread, the others on the pool's threads (the
    kernels release the GIL). Returns when all are done; the first error is raised."""
    if len(tasks) == 1:
        tasks[0]()
        return
    futures = [_thread_pool(len(tasks) - 1).submit(task) for task in tasks[1:]]
    try:
        tasks[0]()
    finally:
        for future in futures:
            future.result()


def _split(count: int, shares: int) -> list[tuple[int, int]]:
    """``range(count)`` cut into ``shares`` contiguous ``(start, stop)`` parts of equal size."""
    bounds = np.linspace(0, count, shares + 1).astype(int)
    return [(int(bounds[k]), int(bounds[k + 1])) for k in range(shares)]


def _center_keys(
    points_by_axis: np.ndarray, params: np.ndarray, keys: np.ndarray, shares: int
) -> None:
    """Pass 1 into ``keys`` (``(height, width)`` int64). With ``shares`` > 1, contiguous shares
    of the cloud go to threads with key buffers of their own, merged by an element-wise
    minimum (split by rows between the threads too). A key holds the global point index, so
    the merge keeps the serial rule exactly (nearest, then lower index): the result does not
    depend on the number of threads."""
    height, width = keys.shape
    xs, ys, zs = points_by_axis
    buffers = [keys.reshape(-1), *_extra_keys(height, width, shares - 1)]
    points = _split(xs.shape[0], shares)

    def first_pass(k: int) -> Callable[[], None]:
        lo, hi = points[k]
        out = buffers[k]

        def run() -> None:
            out.fill(EMPTY_KEY)
            kernels().zbuffer_centers(
                xs[lo:hi], ys[lo:hi], zs[lo:hi], params, width, height, lo, out
            )

        return run

    if shares == 1:
        first_pass(0)()
        return
    _in_parallel([first_pass(k) for k in range(shares)])
    pixels = _split(height * width, shares)

    def merge(lo: int, hi: int) -> Callable[[], None]:
        def run() -> None:
            for other in buffers[1:]:
                np.minimum(buffers[0][lo:hi], other[lo:hi], out=buffers[0][lo:hi])

        return run

    _in_parallel([merge(lo, hi) for lo, hi in pixels])


def _extra_keys(height: int, width: int, count: int) -> list[np.ndarray]:
    """``count`` flat key buffers for the parallel first pass, reused like the workspace."""
    cached = getattr(_workspaces, "extra", [])
    if len(cached) < count or (cached and cached[0].shape != (height * width,)):
        cached = [np.empty(height * width, np.int64) for _ in range(count)]
        _workspaces.extra = cached
    return cached[:count]


def _shares(points: int, threads: int) -> int:
    """How many threads a render of ``points`` points uses: at most ``threads``, and one per
    ``_POINTS_PER_THREAD`` points (below that, handing work to a thread costs what it saves)."""
    return max(1, min(threads, points // _POINTS_PER_THREAD))


def index_window(
    points_by_axis: np.ndarray,
    camera: Camera,
    rows: tuple[int, int],
    columns: tuple[int, int],
    near: float = 1e-6,
) -> np.ndarray:
    """The index buffer of a splat-1 render from ``camera``, for the pixel window ``rows`` x
    ``columns`` (half-open) only: ``(rows, columns)`` int32, -1 where empty.

    The renderer's own first pass (nearest point per pixel, ties to the lower index) on a
    camera whose principal point is moved to the window's corner, so a 1M-point scene costs
    one projection pass and no full-size z-buffer (``spatial.locate``)."""
    top, bottom = rows
    left, right = columns
    if not (0 <= top < bottom <= camera.height and 0 <= left < right <= camera.width):
        raise InvalidInputError(f"window rows {rows}, columns {columns}: outside the image")
    keys = np.empty((bottom - top, right - left), dtype=np.int64)
    _center_keys(points_by_axis, _first_pass_params(camera, near, left, top), keys, 1)
    index = (keys & INDEX_MASK).astype(np.int32)
    index[keys == EMPTY_KEY] = -1
    return index


def rasterize(
    points_by_axis: np.ndarray,
    packed_colors: np.ndarray,
    camera: Camera,
    splat: int,
    max_splat: int,
    background: tuple[int, int, int],
    near: float,
    point_size: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the kernels: ``(image, depth, index)`` of ``camera``'s view. ``points_by_axis`` is
    ``(3, N)`` float32 C-contiguous (x, y, z rows), ``packed_colors`` ``(N,)`` uint32
    (:func:`~think3d.scene.pack_rgb`); ``point_size`` > 0 grows splats near the camera."""
    height, width = camera.height, camera.width
    centers, splatted, scratch = _workspace(height, width)
    shares = _shares(points_by_axis.shape[1], current_threads())
    _center_keys(points_by_axis, _first_pass_params(camera, near), centers, shares)
    rows = _split(height, shares)
    if splat == 1:  # a 1x1 filter is the identity
        if point_size > 0.0:
            splatted[:] = centers
        else:
            splatted = centers
    else:
        side = int(splat)
        _in_parallel(
            [functools.partial(kernels().min_filter_rows, centers, scratch, side, *r) for r in rows]
        )
        _in_parallel(
            [functools.partial(kernels().min_filter_columns, scratch, splatted, side, *r)
             for r in rows]
        )  # fmt: skip
    if point_size > 0.0:
        # A point of world size s at depth z covers f·s/z pixels; the kernel compares depths
        # against f·s/side, so it needs f·s only (no division per pixel).
        size_focal = point_size * max(camera.K[0, 0], camera.K[1, 1])
        kernels().stamp_larger(centers, splatted, int(splat), size_focal, int(max_splat))
    pixels = height * width
    block = _output_block(pixels * 11)
    depth = block[: 4 * pixels].view(np.float32).reshape(height, width)
    index = block[4 * pixels : 8 * pixels].view(np.int32).reshape(height, width)
    image = block[8 * pixels :].reshape(height, width, 3)
    packed_background = pack_rgb(np.asarray([background]))[0]
    keys, image_flat = splatted.reshape(-1), image.reshape(-1, 3)
    depth_flat, index_flat = depth.reshape(-1), index.reshape(-1)
    _in_parallel(
        [functools.partial(kernels().resolve, keys[lo:hi], packed_colors, packed_background,
                           image_flat[lo:hi], depth_flat[lo:hi], index_flat[lo:hi])
         for lo, hi in _split(height * width, shares)]
    )  # fmt: skip
    return image, depth, index
