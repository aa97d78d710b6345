"""think3d: thinking with space for spatial reasoning.

Reconstruct a scene once, render novel views of it (global orbits and ego turns from any input
camera), and let a vision-language model reason over them. See ``docs/architecture.md``.
"""

from think3d.errors import (
    InvalidInputError,
    MissingDependencyError,
    SceneFileError,
    Think3DError,
)
from think3d.geometry import View, ViewMode, ViewOptions, delta_rotation, make_view
from think3d.images import encode_image, load_image, save_image
from think3d.render import GlyphLabel, RenderOptions, RenderResult, render_points, render_view
from think3d.scene import Camera, Scene, load_scene, scene_from_rgbd

__version__ = "0.1.0"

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
