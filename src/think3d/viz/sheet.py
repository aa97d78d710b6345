"""Contact sheets: a grid of captioned views, one row per input camera."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from think3d.geometry import ViewMode, ViewOptions
from think3d.render import RenderOptions, render_view
from think3d.scene import Scene

__all__ = ["CANONICAL_VIEWS", "CanonicalView", "contact_sheet"]


@dataclass(frozen=True)
class CanonicalView:
    """One column of a contact sheet."""

    name: str
    mode: ViewMode
    azimuth: float
    elevation: float

    def label(self, camera: int) -> str:
        """``camera 2 · ego right (60°, 0°)``: camera, view name, (azimuth, elevation)."""
        return f"camera {camera} · {self.name} ({self.azimuth:g}°, {self.elevation:g}°)"


CANONICAL_VIEWS: tuple[CanonicalView, ...] = (
    CanonicalView("ego left", "ego", -60.0, 0.0),
    CanonicalView("ego right", "ego", 60.0, 0.0),
    CanonicalView("ego up", "ego", 0.0, 45.0),
    CanonicalView("global left", "global", -45.0, 30.0),
    CanonicalView("global right", "global", 45.0, 30.0),
    CanonicalView("global top-down", "global", 0.0, 90.0),
)


def contact_sheet(
    scene: Scene,
    *,
    tile: int = 256,
    cameras: Sequence[int] | None = None,
    canonical_views: Sequence[CanonicalView] = CANONICAL_VIEWS,
    view_options: ViewOptions | None = None,
    render_options: RenderOptions | None = None,
    on_tile: Callable[[], None] | None = None,
) -> np.ndarray:
    """Render every camera under every view into one captioned grid.

    Args:
        scene: the scene.
        tile: long side of each view in pixels.
        cameras: 1-based camera numbers, one row each; default: every camera.
        canonical_views: the columns.
        view_options: passed to :func:`~think3d.render.render_view`.
        render_options: passed to :func:`~think3d.render.render_view`.
        on_tile: called after each tile (progress bars).

    Returns:
        sheet: ``(rows * (h + caption), columns * w, 3)`` uint8 RGB.
    """
    font_size = max(12, tile // 18)
    caption_height = int(font_size * 1.6)
    rows = []
    for number in cameras or range(1, scene.num_cameras + 1):
        tiles = []
        for view in canonical_views:
            result = render_view(
                scene,
                number,
                view.mode,
                view.azimuth,
                view.elevation,
                tile,
                view_options=view_options,
                render_options=render_options,
            )
            tiles.append(_with_caption(result.image, view.label(number), font_size, caption_height))
            if on_tile is not None:
                on_tile()
        height = max(t.shape[0] for t in tiles)
        width = max(t.shape[1] for t in tiles)
        rows.append(np.concatenate([_pad(t, height, width) for t in tiles], axis=1))
    return np.concatenate(rows, axis=0)


def _with_caption(image: np.ndarray, text: str, font_size: int, caption_height: int) -> np.ndarray:
    # Shrink the font until the caption fits the tile (never below 8 px).
    font = ImageFont.load_default(size=font_size)
    while font_size > 8 and font.getlength(text) > image.shape[1] - 8:
        font_size -= 1
        font = ImageFont.load_default(size=font_size)
    canvas = Image.new("RGB", (image.shape[1], image.shape[0] + caption_height), (255, 255, 255))
    canvas.paste(Image.fromarray(image), (0, caption_height))
    ImageDraw.Draw(canvas).text(
        (4, caption_height // 2), text, fill=(0, 0, 0), font=font, anchor="lm"
    )
    return np.asarray(canvas)


def _pad(image: np.ndarray, height: int, width: int) -> np.ndarray:
    padded = np.full((height, width, 3), 255, dtype=np.uint8)
    padded[: image.shape[0], : image.shape[1]] = image
    return padded
