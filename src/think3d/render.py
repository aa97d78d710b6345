"""The point renderer: z-buffer splatting of a colored cloud, plus the camera glyph overlay.

Public entry points, ordered data → camera → size → keyword options (``view_options``:
how the view camera is built; ``render_options``: how points are drawn):

* :func:`render_points` draws any points with any :class:`~think3d.scene.Camera` (its ``width``
  x ``height`` is the output size); :func:`render_scene` does the same for a scene's cloud,
  from the scene's cached layout.
* :func:`render_view` is the Think3D tool: ``render_view(scene, camera, mode, azimuth,
  elevation)`` builds the view camera (``think3d.geometry``) and draws the scene, with a
  frustum and a number for every input camera in global views.

Rendering rules (tested against a NumPy reference in ``tests/reference_renderer.py``):
nearest point wins (equal depth: the lower index); a point is drawn when its depth exceeds
``near`` and its center pixel lies inside the image; it covers a square of ``splat`` pixels
(or a depth-dependent size, see :class:`RenderOptions`) around its center pixel; empty pixels
get the uniform ``background``, and no surface pixel has exactly that color.
"""

from __future__ import annotations

import functools
import math
import sys
import threading
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from think3d._aot import kernels
from think3d._checks import check_array
from think3d._deprecation import renamed_keyword
from think3d._keys import EMPTY_KEY, INDEX_MASK
from think3d.errors import InvalidInputError
from think3d.geometry import ViewMode, ViewOptions, make_view
from think3d.scene import Camera, Scene, pack_rgb
from think3d.threads import current_threads

__all__ = [
    "GlyphLabel",
    "RenderOptions",
    "RenderResult",
    "render_points",
    "render_scene",
    "render_view",
]

RGB = tuple[int, int, int]

# Glyph colors: a saturated yellow for the anchor, white for the others; labels are black text
# on a filled box of that color with a black border, readable on any scene.
_ANCHOR_COLOR: RGB = (255, 200, 0)
_CAMERA_COLOR: RGB = (255, 255, 255)
_LABEL_TEXT: RGB = (0, 0, 0)


@dataclass(frozen=True)
class RenderOptions:
    """How points become pixels.

    Args:
        splat: side of the square each point covers, in pixels (≥ 1); with ``point_size`` set,
            the smallest side.
        point_size: world-space size of a point; when set, a point at depth z covers
            ``round(fx * point_size / z)`` pixels (clamped to ``[splat, max_splat]``), which
            closes the holes between points when the camera moves close to a surface.
            ``"auto"`` uses 1.5 x the scene's :attr:`~think3d.scene.Scene.point_spacing` (in
            :func:`render_view`).
        max_splat: largest side of a depth-dependent splat, in pixels.
        background: RGB of empty pixels. Surface pixels of exactly this color are moved by one
            level so the two can never be confused.
        near: points closer than this (camera z, world units) are culled; ``None`` uses
            ``1e-3`` times the scene radius in :func:`render_view` and ``1e-6`` otherwise.
    """

    splat: int = 3
    point_size: float | str | None = None
    max_splat: int = 9
    background: RGB = (0, 0, 0)
    near: float | None = None

    def __post_init__(self) -> None:
        if int(self.splat) != self.splat or self.splat < 1:
            raise InvalidInputError(f"splat: must be a positive integer, got {self.splat}")
        if int(self.max_splat) != self.max_splat or self.max_splat < self.splat:
            raise InvalidInputError(
                f"max_splat: must be an integer ≥ splat ({self.splat}), got {self.max_splat}"
            )
        size = self.point_size
        if (
            size is not None
            and size != "auto"
            and not (isinstance(size, int | float) and math.isfinite(size) and size > 0)
        ):
            raise InvalidInputError(f"point_size: expected > 0, 'auto' or None, got {size!r}")
        if len(self.background) != 3 or not all(0 <= int(c) <= 255 for c in self.background):
            raise InvalidInputError(
                f"background: expected an RGB triple 0..255, got {self.background!r}"
            )
        if self.near is not None and not self.near > 0:
            raise InvalidInputError(f"near: must be > 0, got {self.near}")


# Splats slightly larger than the point spacing overlap, so pixel rounding leaves no cracks.
_AUTO_POINT_SIZE = 1.5
# render_view grows splats near the camera by default; render_points has no scene to measure.
_VIEW_DEFAULTS = RenderOptions(point_size="auto")


@dataclass(frozen=True)
class GlyphLabel:
    """Where a camera's number was drawn: its 1-based ``camera`` and the label box.

    The box spans pixel columns ``[left, right)`` and rows ``[top, bottom)``.
    """

    camera: int
    left: int
    top: int
    right: int
    bottom: int
    is_anchor: bool


@dataclass(frozen=True, eq=False)
class RenderResult:
    """A rendered view.

    Args:
        image: ``(H, W, 3)`` uint8 RGB, glyphs included.
        depth: ``(H, W)`` float32 camera z of the visible point; ``inf`` where empty.
        index: ``(H, W)`` int32 index of the visible point; ``-1`` where empty.
        camera: the camera the view was rendered with.
        labels: the camera labels drawn (global views).
    """

    image: np.ndarray
    depth: np.ndarray
    index: np.ndarray
    camera: Camera
    labels: tuple[GlyphLabel, ...] = field(default=())

    @property
    def mask(self) -> np.ndarray:
        """``(H, W)`` bool: pixels covered by a point (glyphs not counted)."""
        return self.index >= 0

    @property
    def coverage(self) -> float:
        """Share of pixels covered by a point."""
        return float(self.mask.mean())


def render_points(
    points_world: np.ndarray,
    colors: np.ndarray,
    camera: Camera,
    *,
    render_options: RenderOptions | None = None,
    options: RenderOptions | None = None,
) -> RenderResult:
    """Draw a colored point cloud with a pinhole camera.

    Args:
        points_world: ``(N, 3)`` float32 (other floats are converted); N may be 0.
        colors: ``(N, 3)`` uint8 RGB.
        camera: the camera; the output is ``camera.height`` x ``camera.width``.
        render_options: see :class:`RenderOptions`.
        options: deprecated name of ``render_options`` (removed in 0.3.0).

    Returns:
        A :class:`RenderResult` without labels.
    """
    if options is not None:
        render_options = renamed_keyword("render_points", "options", options, "render_options",
                                         render_options)  # fmt: skip
    options = render_options or RenderOptions()
    dims: dict[str, int] = {}
    points_world = check_array("points_world", points_world, ("N", 3), dims=dims, finite=False)
    colors = check_array("colors", colors, ("N", 3), dims=dims)
    if colors.dtype != np.uint8:
        raise InvalidInputError(f"colors: expected uint8 RGB, got {colors.dtype}")
    point_size = options.point_size
    if point_size == "auto":
        raise InvalidInputError("point_size: 'auto' needs a scene; use render_view or a number")
    if len(points_world) >= 2**31:
        raise InvalidInputError("points_world: at most 2**31 - 1 points can be rendered")
    near = options.near if options.near is not None else 1e-6
    return _render(
        np.ascontiguousarray(points_world.T, dtype=np.float32),
        pack_rgb(colors),
        camera,
        options,
        near,
        float(point_size) if point_size is not None else 0.0,
    )


def render_scene(
    scene: Scene, camera: Camera, *, render_options: RenderOptions | None = None
) -> RenderResult:
    """:func:`render_points` of ``scene``'s points and colors with any ``camera``, from the
    scene's cached render layout (no per-call transpose and color packing: ~3 ms at 1M
    points); ``point_size="auto"`` is the scene's, as in :func:`render_view`. No glyphs."""
    options = render_options or RenderOptions()
    near = options.near if options.near is not None else 1e-6
    return _render(
        scene.points_by_axis, scene.packed_colors, camera, options, near,
        _point_size(options, scene),
    )  # fmt: skip


def _point_size(options: RenderOptions, scene: Scene) -> float:
    """The world size of a point (0: fixed splats); ``"auto"`` from the scene's spacing."""
    if options.point_size == "auto":
        return _AUTO_POINT_SIZE * scene.point_spacing
    return float(options.point_size) if options.point_size is not None else 0.0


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


def _render(
    points_by_axis: np.ndarray,
    packed_colors: np.ndarray,
    camera: Camera,
    options: RenderOptions,
    near: float,
    point_size: float,
) -> RenderResult:
    """Run the kernels; ``points_by_axis`` is ``(3, N)`` float32 C-contiguous (x, y, z rows),
    ``packed_colors`` ``(N,)`` uint32 (:func:`~think3d.scene.pack_rgb`)."""
    height, width = camera.height, camera.width
    centers, splatted, scratch = _workspace(height, width)
    shares = _shares(points_by_axis.shape[1], current_threads())
    _center_keys(points_by_axis, _first_pass_params(camera, near), centers, shares)
    rows = _split(height, shares)
    if options.splat == 1:  # a 1x1 filter is the identity
        if point_size > 0.0:
            splatted[:] = centers
        else:
            splatted = centers
    else:
        side = int(options.splat)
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
        kernels().stamp_larger(
            centers, splatted, int(options.splat), size_focal, int(options.max_splat)
        )
    pixels = height * width
    block = _output_block(pixels * 11)
    depth = block[: 4 * pixels].view(np.float32).reshape(height, width)
    index = block[4 * pixels : 8 * pixels].view(np.int32).reshape(height, width)
    image = block[8 * pixels :].reshape(height, width, 3)
    background = pack_rgb(np.asarray([options.background]))[0]
    keys, image_flat = splatted.reshape(-1), image.reshape(-1, 3)
    depth_flat, index_flat = depth.reshape(-1), index.reshape(-1)
    _in_parallel(
        [functools.partial(kernels().resolve, keys[lo:hi], packed_colors, background,
                           image_flat[lo:hi], depth_flat[lo:hi], index_flat[lo:hi])
         for lo, hi in _split(height * width, shares)]
    )  # fmt: skip
    return RenderResult(image=image, depth=depth, index=index, camera=camera)


def render_view(
    scene: Scene,
    camera: int | Camera,
    mode: ViewMode,
    azimuth: float = 0.0,
    elevation: float = 0.0,
    size: int | tuple[int, int] = 512,
    *,
    view_options: ViewOptions | None = None,
    render_options: RenderOptions | None = None,
    glyphs: bool | None = None,
    view: ViewOptions | None = None,
    options: RenderOptions | None = None,
) -> RenderResult:
    """Render the Think3D tool's view of a scene.

    Args:
        scene: the reconstructed scene.
        camera: the anchor: an input camera's number (counted from 1; its glyph is
            highlighted), or a camera of its own, such as :func:`~think3d.geometry.scene_anchor`
            (Table 3 row 1; no glyph highlighted).
        mode: ``"global"`` or ``"ego"``, see :mod:`think3d.geometry` for the angle senses.
        azimuth: degrees in [−180, 180]; global: > 0 views from further right; ego: turns right.
        elevation: degrees in [−90, 90]; global: > 0 views from above; ego: looks up.
        size: the long side in pixels (anchor aspect), or ``(width, height)``.
        view_options: how the view camera is built (zoom, back-off, ego field of view).
        render_options: how points are drawn; default ``RenderOptions(point_size="auto")``.
        glyphs: draw every input camera as a numbered frustum; default: on for global views,
            off for ego views. Glyphs are drawn on top of the points (not occluded), so every
            camera stays findable even behind a wall.
        view, options: deprecated names of ``view_options`` and ``render_options`` (removed
            in 0.3.0).

    Returns:
        A :class:`RenderResult`; ``labels`` lists the drawn camera numbers and their boxes.
    """
    if view is not None or options is not None:
        view_options = renamed_keyword("render_view", "view", view, "view_options", view_options)
        render_options = renamed_keyword("render_view", "options", options, "render_options",
                                         render_options)  # fmt: skip
    chosen = render_options or _VIEW_DEFAULTS
    made = make_view(scene, camera, mode, azimuth, elevation, size, view_options=view_options)
    render_camera = made.camera
    near = chosen.near if chosen.near is not None else 1e-3 * scene.radius
    if made.near is not None:  # a backed-off global view cuts away what lies in front
        near = max(near, made.near)
    result = _render(
        scene.points_by_axis,
        scene.packed_colors,
        render_camera,
        chosen,
        near,
        _point_size(chosen, scene),
    )
    if glyphs if glyphs is not None else mode == "global":
        highlight = None if isinstance(camera, Camera) else int(camera)
        labels = draw_camera_glyphs(result.image, scene, render_camera, anchor=highlight)
        result = RenderResult(
            image=result.image,
            depth=result.depth,
            index=result.index,
            camera=render_camera,
            labels=labels,
        )
    return result


def draw_camera_glyphs(
    image: np.ndarray, scene: Scene, camera: Camera, *, anchor: int | None = None
) -> tuple[GlyphLabel, ...]:
    """Draw every input camera of ``scene`` as a numbered frustum onto ``image`` in place.

    Args:
        image: ``(H, W, 3)`` uint8, rendered with ``camera``.
        scene: its cameras are drawn.
        camera: the camera ``image`` was rendered with.
        anchor: 1-based number of the camera to highlight.

    Returns:
        The labels drawn; a camera whose center is behind ``camera`` or outside the image gets
        its visible frustum edges but no label.
    """
    _check_canvas(image)
    near = 1e-3 * scene.radius
    long_side = max(camera.width, camera.height)
    # Sizes relative to the image, with floors: after a VLM's resize to ~448 px a 1-px line
    # or a 12-px digit is no longer legible (22 px was the smallest read reliably).
    thickness = max(2, round(long_side / 256))
    font_size = max(22, round(long_side * 0.043))
    # The anchor goes last for its lines (drawn on top) and first for its label (best spot).
    numbers = [n for n in range(1, scene.num_cameras + 1) if n != anchor]
    if anchor is not None and 1 <= anchor <= scene.num_cameras:
        numbers.append(anchor)
    # All edges of all frustums are projected at once and drawn by one kernel call: per-edge
    # NumPy and kernel calls cost more than the whole point render at 1M points.
    starts, ends = _frustum_edges(scene)
    segments, visible = _clip_segments(camera, starts.reshape(-1, 3), ends.reshape(-1, 3), near)
    edges_per_camera = starts.shape[1]
    order = np.concatenate(
        [np.arange(edges_per_camera) + (number - 1) * edges_per_camera for number in numbers]
    )
    order = order[visible[order]]
    is_anchor_edge = order // edges_per_camera == (anchor - 1 if anchor is not None else -1)
    colors = np.where(is_anchor_edge[:, None], _ANCHOR_COLOR, _CAMERA_COLOR).astype(np.uint8)
    kernels().draw_segments(
        image, segments[order], colors, thickness + is_anchor_edge.astype(np.int64)
    )
    apex_uv, apex_z = camera.project(starts[:, 0])
    apexes: dict[int, tuple[float, float]] = {}
    for number in numbers:
        (u, v), z = apex_uv[number - 1], apex_z[number - 1]
        if z > near and -0.5 <= u < camera.width - 0.5 and -0.5 <= v < camera.height - 0.5:
            apexes[number] = (float(u), float(v))
    labels: list[GlyphLabel] = []
    for number in reversed(numbers):
        if number in apexes:
            u, v = apexes[number]
            labels.append(
                _draw_label(image, str(number), u, v, font_size, number == anchor, labels)
            )
    return tuple(sorted(labels, key=lambda label: label.camera))


_MARKER_COLOR: RGB = (255, 64, 64)


def _check_canvas(image: np.ndarray) -> None:
    """Drawing kernels write ``(H, W, 3)`` uint8 C-contiguous images in place (the compiled
    ones do not check layouts): anything else is refused here."""
    if not (
        isinstance(image, np.ndarray)
        and image.dtype == np.uint8
        and image.ndim == 3
        and image.shape[2] == 3
        and image.flags.c_contiguous
        and image.flags.writeable
    ):
        raise InvalidInputError(
            "image: expected a writable C-contiguous (H, W, 3) uint8 array "
            "(np.ascontiguousarray(image) makes one)"
        )


def _box_pad(font_size: int) -> int:
    """The margin between a label's text and its box."""
    return max(3, font_size // 6)


def draw_text_box(
    image: np.ndarray, text: str, left: int, top: int, font_size: int, fill: RGB = _CAMERA_COLOR
) -> tuple[int, int, int, int]:
    """Black ``text`` on a filled box with a black border, its top-left corner at (left, top)
    (moved inside the image); returns the box as (left, top, right, bottom)."""
    mask = _text_mask(text, font_size)
    pad = _box_pad(font_size)
    box_h, box_w = mask.shape[0] + 2 * pad, mask.shape[1] + 2 * pad
    height, width = image.shape[:2]
    # Python's min/max, not np.clip: a dozen labels a frame, and np.clip costs ~10 µs a call.
    left = min(max(int(left), 0), max(0, width - box_w))
    top = min(max(int(top), 0), max(0, height - box_h))
    right, bottom = min(width, left + box_w), min(height, top + box_h)
    image[top:bottom, left:right] = 0
    image[top + 1 : bottom - 1, left + 1 : right - 1] = fill
    region = image[top + pad : bottom - pad, left + pad : right - pad]
    region[mask[: region.shape[0], : region.shape[1]]] = _LABEL_TEXT
    return left, top, right, bottom


def draw_marker(image: np.ndarray, text: str, u: float, v: float) -> None:
    """A named point: a cross at pixel (u, v) and its name in a box beside it (``locate``'s
    points on the top-down map)."""
    _check_canvas(image)
    long_side = max(image.shape[:2])
    arm = max(5, round(long_side / 64))
    thickness = max(2, round(long_side / 256))
    color = np.asarray(_MARKER_COLOR, dtype=np.uint8)
    kernels().draw_segment(image, u - arm, v - arm, u + arm, v + arm, color, thickness)
    kernels().draw_segment(image, u - arm, v + arm, u + arm, v - arm, color, thickness)
    font_size = max(16, round(long_side * 0.035))
    draw_text_box(image, text, round(u) + arm + 2, round(v) - arm - font_size, font_size,
                  _MARKER_COLOR)  # fmt: skip


def draw_scale_bar(image: np.ndarray, length_px: float, text: str) -> None:
    """A horizontal bar of ``length_px`` pixels with end ticks and its length as text, in the
    bottom-left corner."""
    _check_canvas(image)
    height, width = image.shape[:2]
    thickness = max(2, round(max(height, width) / 256))
    x0, y = 0.04 * width, height - 0.05 * height
    x1 = x0 + length_px
    for color, extra in ((np.zeros(3, np.uint8), 2), (np.full(3, 255, np.uint8), 0)):
        kernels().draw_segment(image, x0, y, x1, y, color, thickness + extra)
        for x in (x0, x1):
            kernels().draw_segment(image, x, y - 3 * thickness, x, y + 3 * thickness, color,
                                  thickness + extra)  # fmt: skip
    font_size = max(16, round(max(height, width) * 0.035))
    draw_text_box(image, text, round(x0), round(y) - 4 * thickness - font_size - 8, font_size)


_frustums: weakref.WeakKeyDictionary[Scene, tuple[np.ndarray, np.ndarray]] = (
    weakref.WeakKeyDictionary()
)


def _frustum_edges(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points, ``(cameras, 9, 3)`` world each, of every camera's frustum: four
    edges from the apex (the camera center; ``starts[:, 0]``) to the image corners at 0.15
    scene radii along the axis, the four sides of that image, and a short tick on its top edge
    that tells up from down. Kept per scene (scenes are immutable) while the scene lives."""
    cached = _frustums.get(scene)
    if cached is None:
        cached = _frustum_edges_of(scene.cameras, 0.15 * scene.radius)
        _frustums[scene] = cached
    return cached


def _frustum_edges_of(cameras: Sequence[Camera], depth: float) -> tuple[np.ndarray, np.ndarray]:
    corners_px = np.array([[[-0.5, -0.5, 1], [c.width - 0.5, -0.5, 1],
                            [c.width - 0.5, c.height - 0.5, 1], [-0.5, c.height - 0.5, 1]]
                           for c in cameras])  # fmt: skip
    inverse_k = np.linalg.inv(np.stack([c.K for c in cameras]))
    rotations = np.stack([c.R for c in cameras])
    apexes = np.stack([c.t for c in cameras])[:, None, :]
    corners_cam = corners_px @ inverse_k.transpose(0, 2, 1) * depth
    corners = corners_cam @ rotations.transpose(0, 2, 1) + apexes
    following = np.roll(corners, -1, axis=1)
    top_mid = (corners[:, 0] + corners[:, 1]) / 2
    bottom_mid = (corners[:, 2] + corners[:, 3]) / 2
    tick_end = top_mid + (top_mid - bottom_mid) * 0.25
    starts = np.concatenate([np.repeat(apexes, 4, axis=1), corners, top_mid[:, None]], axis=1)
    ends = np.concatenate([corners, following, tick_end[:, None]], axis=1)
    starts.setflags(write=False)
    ends.setflags(write=False)
    return starts, ends


def _clip_segments(
    camera: Camera, starts: np.ndarray, ends: np.ndarray, near: float
) -> tuple[np.ndarray, np.ndarray]:
    """Project world segments ``(E, 3)`` to pixels, clipped to ``z > near``.

    Returns ``(E, 4)`` pixel coordinates ``(x0, y0, x1, y1)`` and ``(E,)`` bool: False for a
    segment wholly behind the near plane. A segment crossing it is cut there: projecting a
    point behind the camera would flip it across the image and draw a line through the view.
    """
    a = camera.world_to_camera(starts)
    b = camera.world_to_camera(ends)
    behind_a, behind_b = a[:, 2] <= near, b[:, 2] <= near
    visible = ~(behind_a & behind_b)
    crossing = (behind_a ^ behind_b)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        f = ((near - a[:, 2]) / (b[:, 2] - a[:, 2]))[:, None]
        clipped = a + f * (b - a)
    a = np.where(crossing & behind_a[:, None], clipped, a)
    b = np.where(crossing & behind_b[:, None], clipped, b)
    fx, fy, cx, cy = camera.K[0, 0], camera.K[1, 1], camera.K[0, 2], camera.K[1, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        pixels = np.stack(
            [fx * a[:, 0] / a[:, 2] + cx, fy * a[:, 1] / a[:, 2] + cy,
             fx * b[:, 0] / b[:, 2] + cx, fy * b[:, 1] / b[:, 2] + cy], axis=1,
        )  # fmt: skip
    return pixels, visible


@functools.lru_cache(maxsize=256)
def _text_mask(text: str, font_size: int) -> np.ndarray:
    """``(h, w)`` bool mask of ``text`` in Pillow's bundled font, tightly cropped."""
    from PIL import Image, ImageDraw, ImageFont  # 20 ms: paid by the first label, not import

    font = ImageFont.load_default(size=font_size)
    left, top, right, bottom = font.getbbox(text)
    canvas = Image.new("L", (int(right - left), int(bottom - top)), 0)
    ImageDraw.Draw(canvas).text((-left, -top), text, fill=255, font=font)
    mask = np.asarray(canvas) >= 128
    mask.setflags(write=False)
    return mask


def _draw_label(
    image: np.ndarray,
    text: str,
    u: float,
    v: float,
    font_size: int,
    is_anchor: bool,
    placed: Sequence[GlyphLabel],
) -> GlyphLabel:
    """Black text on a filled box (yellow for the anchor) with a black border, near (u, v).

    The box goes up and to the right of the apex; where it would overlap a label already
    placed (cameras that stand close together), it slides right, then left, then down.
    """
    mask = _text_mask(text, font_size)
    pad = _box_pad(font_size)
    box_h, box_w = mask.shape[0] + 2 * pad, mask.shape[1] + 2 * pad
    height, width = image.shape[:2]
    left, top = _free_spot(round(u) + 4, round(v) - 4 - box_h, box_w, box_h, width, height, placed)
    fill = _ANCHOR_COLOR if is_anchor else _CAMERA_COLOR
    left, top, right, bottom = draw_text_box(image, text, left, top, font_size, fill)
    return GlyphLabel(
        camera=int(text), left=left, top=top, right=right, bottom=bottom, is_anchor=is_anchor
    )


def _free_spot(
    left: int,
    top: int,
    box_w: int,
    box_h: int,
    width: int,
    height: int,
    placed: Sequence[GlyphLabel],
) -> tuple[int, int]:
    """The first box position near (left, top), inside the image, that overlaps no label."""

    def clamp(x: int, y: int) -> tuple[int, int]:
        return (
            min(max(int(x), 0), max(0, width - box_w)),
            min(max(int(y), 0), max(0, height - box_h)),
        )

    def free(x: int, y: int) -> bool:
        return all(
            x + box_w <= p.left or p.right <= x or y + box_h <= p.top or p.bottom <= y
            for p in placed
        )

    step_x, step_y = box_w + 1, box_h + 1
    for row in range(len(placed) + 1):
        for shift in range(len(placed) + 1):
            for sign in (1, -1):
                x, y = clamp(left + sign * shift * step_x, top + row * step_y)
                if free(x, y):
                    return x, y
    return clamp(left, top)
