"""The point renderer's entry points: z-buffer splatting of a colored cloud (the rasteriser is
:mod:`think3d._raster`), with the camera glyph overlay of :mod:`think3d.draw` in global views.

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

import math
from dataclasses import dataclass, field

import numpy as np

from think3d._checks import check_array
from think3d._deprecation import renamed_keyword
from think3d._raster import rasterize
from think3d.draw import RGB, GlyphLabel, draw_camera_glyphs
from think3d.errors import InvalidInputError
from think3d.geometry import ViewMode, ViewOptions, make_view
from think3d.scene import Camera, Scene, pack_rgb

__all__ = [
    "GlyphLabel",
    "RenderOptions",
    "RenderResult",
    "render_points",
    "render_scene",
    "render_view",
]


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


def _render(
    points_by_axis: np.ndarray,
    packed_colors: np.ndarray,
    camera: Camera,
    options: RenderOptions,
    near: float,
    point_size: float,
) -> RenderResult:
    """The rasteriser's image, depth and index as a result (:func:`~think3d._raster.rasterize`)."""
    image, depth, index = rasterize(
        points_by_axis, packed_colors, camera, int(options.splat), int(options.max_splat),
        options.background, near, point_size,
    )  # fmt: skip
    return RenderResult(image=image, depth=depth, index=index, camera=camera)
