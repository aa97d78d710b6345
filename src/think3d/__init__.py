"""think3d: thinking with space for spatial reasoning.

Reconstruct a scene once, render novel views of it (global orbits and ego turns from any input
camera), and let a vision-language model reason over them. See ``docs/architecture.md``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from think3d.errors import (
    InvalidInputError,
    MissingDependencyError,
    SceneFileError,
    Think3DError,
)

if TYPE_CHECKING:  # the names below load on first use: `think3d --help` never imports numba
    from think3d.geometry import View, ViewMode, ViewOptions, delta_rotation, make_view
    from think3d.images import encode_image, load_image, save_image
    from think3d.render import GlyphLabel, RenderOptions, RenderResult, render_points, render_view
    from think3d.scene import Camera, Scene, load_scene, scene_from_rgbd

__version__ = "0.1.0"

_LAZY = {
    **dict.fromkeys(["View", "ViewMode", "ViewOptions", "delta_rotation", "make_view"], "geometry"),
    **dict.fromkeys(["encode_image", "load_image", "save_image"], "images"),
    **dict.fromkeys(
        ["GlyphLabel", "RenderOptions", "RenderResult", "render_points", "render_view"], "render"
    ),
    **dict.fromkeys(["Camera", "Scene", "load_scene", "scene_from_rgbd"], "scene"),
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(f"think3d.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'think3d' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "Camera",
    "GlyphLabel",
    "InvalidInputError",
    "MissingDependencyError",
    "RenderOptions",
    "RenderResult",
    "Scene",
    "SceneFileError",
    "Think3DError",
    "View",
    "ViewMode",
    "ViewOptions",
    "__version__",
    "delta_rotation",
    "encode_image",
    "load_image",
    "load_scene",
    "make_view",
    "render_points",
    "render_view",
    "save_image",
    "scene_from_rgbd",
]
