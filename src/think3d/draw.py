"""2D overlays drawn onto rendered images in place: every input camera as a numbered frustum
(:func:`draw_camera_glyphs`), text boxes, markers and a scale bar (the top-down map's).

Lines go through one kernel call per image (per-edge calls cost more than a whole render at
1M points); labels are placed where they overlap nothing drawn before.
"""

from __future__ import annotations

import functools
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from think3d._aot import kernels
from think3d.errors import InvalidInputError
from think3d.scene import Camera, Scene

__all__ = [
    "GlyphLabel",
    "draw_camera_glyphs",
    "draw_marker",
    "draw_scale_bar",
    "draw_text_box",
]

RGB = tuple[int, int, int]

# Glyph colors: a saturated yellow for the anchor, white for the others; labels are black text
# on a filled box of that color with a black border, readable on any scene.
_ANCHOR_COLOR: RGB = (255, 200, 0)
_CAMERA_COLOR: RGB = (255, 255, 255)
_LABEL_TEXT: RGB = (0, 0, 0)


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
