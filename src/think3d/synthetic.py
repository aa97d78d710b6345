"""Exact synthetic scenes: ray-cast RGB-D images of box worlds, back-projected into a Scene.

Tests use it to build scenes whose geometry is known exactly, and ``think3d demo-scene`` uses it
so the README's main job runs on a fresh machine with nothing downloaded.

Convention:
    World coordinates follow camera 1 of the demo room: x right, y *down*, z forward (OpenCV),
    so "above" means smaller y. Faces are named by their outward normal: ``-y`` is a top face.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from think3d.errors import InvalidInputError
from think3d.geometry import look_at
from think3d.scene import Camera, Scene, scene_from_rgbd

__all__ = [
    "Box",
    "demo_room",
    "demo_room_views",
    "pinhole",
    "raycast",
    "scene_from_boxes",
    "views_of_boxes",
]

Face = Literal["-x", "+x", "-y", "+y", "-z", "+z"]
_FACES: tuple[Face, ...] = ("-x", "+x", "-y", "+y", "-z", "+z")
# A little per-face shading so that edges stay visible without changing an object's hue.
_SHADE = {"-x": 0.85, "+x": 0.85, "-y": 1.0, "+y": 0.7, "-z": 0.93, "+z": 0.93}


@dataclass(frozen=True)
class Box:
    """An axis-aligned box.

    Args:
        low: the minimum corner, ``(3,)``.
        high: the maximum corner, ``(3,)``.
        color: RGB of every face, unless ``face_colors`` names it.
        face_colors: per-face RGB, keyed by outward normal (``"+x"``, ``"-y"``, ...).
        inside: a room: rays start inside and see its inner faces.
        checker: side of a checkerboard texture in world units (darker squares), or ``None``.
        open_faces: faces of a room that are left out (e.g. ``("-y",)``: no ceiling).
        noise: side of a random-intensity block texture in world units (two octaves), or
            ``None``: gives feature matchers (SIFT) something to hold on to.
    """

    low: tuple[float, float, float]
    high: tuple[float, float, float]
    color: tuple[int, int, int] = (200, 200, 200)
    face_colors: dict[str, tuple[int, int, int]] = field(default_factory=dict)
    inside: bool = False
    checker: float | None = None
    open_faces: tuple[str, ...] = ()
    noise: float | None = None

    def __post_init__(self) -> None:
        if not all(lo < hi for lo, hi in zip(self.low, self.high, strict=True)):
            raise InvalidInputError(f"Box: low {self.low} must be below high {self.high}")
        unknown = (set(self.face_colors) | set(self.open_faces)) - set(_FACES)
        if unknown:
            raise InvalidInputError(f"Box.face_colors: unknown faces {sorted(unknown)}")


def pinhole(width: int, height: int, fov_deg: float = 70.0) -> np.ndarray:
    """Intrinsics ``(3, 3)`` with a horizontal field of view and the principal point centered."""
    focal = (width / 2) / np.tan(np.radians(fov_deg) / 2)
    return np.array([[focal, 0, (width - 1) / 2], [0, focal, (height - 1) / 2], [0, 0, 1.0]])


def raycast(boxes: Sequence[Box], camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Render boxes exactly.

    Returns:
        image: ``(H, W, 3)`` uint8 RGB.
        depth: ``(H, W)`` float64 z-depth, ``inf`` where no box is hit.
    """
    v, u = np.mgrid[0 : camera.height, 0 : camera.width]
    rays_cam = np.stack([u, v, np.ones_like(u)], axis=-1).reshape(-1, 3) @ np.linalg.inv(camera.K).T
    # Directions with camera z = 1, so the ray parameter is the z-depth itself.
    directions = rays_cam @ camera.R.T
    origin = camera.t
    best = np.full(len(directions), np.inf)
    colors = np.zeros((len(directions), 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = 1.0 / directions
        for box in boxes:
            t_low = (np.asarray(box.low) - origin) * inverse
            t_high = (np.asarray(box.high) - origin) * inverse
            t_min = np.where(np.isnan(t_low), -np.inf, np.minimum(t_low, t_high))
            t_max = np.where(np.isnan(t_low), np.inf, np.maximum(t_low, t_high))
            t_enter, t_exit = t_min.max(axis=1), t_max.min(axis=1)
            # `positive`: the hit face is the +axis one (entering against the ray, or exiting
            # a room along it).
            if box.inside:
                t_hit, axis = t_exit, t_max.argmin(axis=1)
                hit = (t_enter <= t_exit) & (t_exit > 0)
                positive = directions[np.arange(len(directions)), axis] > 0
            else:
                t_hit, axis = t_enter, t_min.argmax(axis=1)
                hit = (t_enter <= t_exit) & (t_enter > 1e-9)
                positive = directions[np.arange(len(directions)), axis] < 0
            face_index = axis * 2 + np.where(positive, 1, 0)
            for face in box.open_faces:
                hit &= face_index != _FACES.index(face)
            closer = hit & (t_hit < best)
            if not closer.any():
                continue
            best[closer] = t_hit[closer]
            face_colors = np.array(
                [np.asarray(box.face_colors.get(face, box.color)) * _SHADE[face] for face in _FACES]
            )
            shade = face_colors[face_index[closer]]
            if box.checker:
                hit_points = origin + directions[closer] * t_hit[closer, None]
                cells = np.floor(hit_points / box.checker + 1e-6).astype(np.int64).sum(axis=1)
                shade = shade * np.where(cells % 2 == 0, 1.0, 0.75)[:, None]
            if box.noise:
                hit_points = origin + directions[closer] * t_hit[closer, None]
                shade = shade * _block_noise(hit_points, box.noise)[:, None]
            colors[closer] = shade
    image = (
        np.clip(np.round(colors), 0, 255).astype(np.uint8).reshape(camera.height, camera.width, 3)
    )
    return image, best.reshape(camera.height, camera.width)


def _block_noise(points: np.ndarray, cell: float) -> np.ndarray:
    """Deterministic random intensity in [0.3, 1] per world cell, two octaves."""
    total = np.zeros(len(points))
    for scale, weight in ((cell, 0.6), (cell / 3, 0.4)):
        cells = np.floor(points / scale + 1e-6).astype(np.int64)
        hashed = (cells * np.array([73856093, 19349663, 83492791])).sum(axis=1) % 1_000_003
        hashed = (hashed * 2654435761) % 2**32
        total += weight * (hashed / 2**32)
    return 0.3 + 0.7 * total


def scene_from_boxes(boxes: Sequence[Box], cameras: Sequence[Camera], *, name: str) -> Scene:
    """Ray-cast every camera and back-project the RGB-D images into one exact scene."""
    return views_of_boxes(boxes, cameras, name=name)[0]


def views_of_boxes(
    boxes: Sequence[Box], cameras: Sequence[Camera], *, name: str
) -> tuple[Scene, list[np.ndarray]]:
    """The exact scene and the RGB images its cameras saw (the inputs of a question)."""
    rendered = [raycast(boxes, camera) for camera in cameras]
    images = [image for image, _ in rendered]
    scene = scene_from_rgbd(
        images,
        [depth for _, depth in rendered],
        cameras,
        source={"backend": "synthetic", "name": name},
    )
    return scene, images


def demo_room(width: int = 320, height: int = 240) -> Scene:
    """The demo room's scene (see :func:`demo_room_views`)."""
    return demo_room_views(width, height)[0]


def demo_room_views(width: int = 320, height: int = 240) -> tuple[Scene, list[np.ndarray]]:
    """A small room with distinct colored objects, seen by four cameras: the exact scene and
    the four RGB images.

    Camera 1 stands at the origin looking along +z. A red cube stands to its right, a blue one
    to its left, a green cube on a table ahead, a yellow box far right, a magenta one far left;
    the floor is a brown checkerboard, walls are light grey, and the room has no ceiling.
    """
    boxes = [
        # No ceiling: reconstructions rarely have one, and it would hide top-down views.
        Box(
            (-4, -1.6, -3),
            (4, 1.2, 6),
            color=(205, 205, 200),
            inside=True,
            checker=1.0,
            face_colors={"+y": (150, 110, 70)},
            open_faces=("-y",),
        ),
        Box((1.2, 0.2, 2.0), (2.2, 1.2, 3.0), color=(220, 30, 30)),  # red, right
        Box((-2.2, 0.2, 2.0), (-1.2, 1.2, 3.0), color=(30, 60, 220)),  # blue, left
        Box((-0.6, 0.5, 3.6), (0.6, 1.2, 4.6), color=(120, 90, 60)),  # table
        Box((-0.25, 0.0, 3.85), (0.25, 0.5, 4.35), color=(40, 190, 60)),  # green, on the table
        Box((2.6, -0.2, 4.2), (3.6, 1.2, 5.2), color=(230, 200, 20)),  # yellow, far right
        Box((-3.6, 0.4, 4.4), (-2.8, 1.2, 5.4), color=(200, 40, 200)),  # magenta, far left
    ]
    K = pinhole(width, height, fov_deg=75.0)
    eyes_targets = [
        ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
        ((2.5, -0.4, 0.5), (0.0, 0.5, 3.5)),
        ((-2.5, -0.4, 0.5), (0.0, 0.5, 3.5)),
        ((0.0, -1.0, 5.5), (0.0, 0.6, 2.0)),
    ]
    cameras = [
        Camera(
            K=K,
            R=look_at(np.array(eye), np.array(target)),
            t=np.array(eye),
            width=width,
            height=height,
        )
        for eye, target in eyes_targets
    ]
    return views_of_boxes(boxes, cameras, name="demo_room")
