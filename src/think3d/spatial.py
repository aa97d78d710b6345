"""Geometry read from a reconstruction instead of from pictures: where a camera stands and
looks relative to another, the 3D point behind a pixel of an input image, and the distance and
direction between two such places.

These are the computations of the spatial tools (``camera_pose``, ``locate``, ``measure``);
each returns a frozen record with ``to_json()`` (the exact fields a program checks) and
``sentence()`` (what the model reads). Conventions: the world is camera 1's OpenCV frame,
cameras are numbered from 1, a direction "in a camera's frame" is ``right`` = +x, ``up`` = −y,
``forward`` = +z, "up" for headings is :func:`~think3d.geometry.gravity_up` (the mean of the
cameras' up directions), angles are degrees, and lengths are in the scene's units (``scene``;
``metres`` only for a metric backend, which no supported preset is: Pi3 is scale-free).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from think3d._checks import is_number
from think3d._raster import index_window
from think3d.draw import draw_camera_glyphs, draw_marker, draw_scale_bar
from think3d.errors import InvalidInputError
from think3d.geometry import elevation_angle, gravity_up, heading_angle
from think3d.limits import MAX_RENDER_SIDE
from think3d.render import RenderOptions, render_scene
from think3d.scene import Camera, Scene, median

__all__ = [
    "GROUNDING_SCALE",
    "CameraPose",
    "Direction",
    "LocatedPoint",
    "Measurement",
    "Place",
    "TopDownMap",
    "camera_pose",
    "locate",
    "measure",
    "scene_units",
    "top_down_map",
]

GROUNDING_SCALE = 1000
"""Pixel coordinates from the model are 0–1000 of the image's width and height (Qwen-VL's
grounding convention): 0 is the left / top edge, 1000 the right / bottom edge."""

MIN_SUPPORT = 3
"""Fewest visible points a box must cover for its median to be a located point."""


def scene_units(scene: Scene) -> str:
    """``"metres"`` when the scene's backend is metric, else ``"scene"`` (Pi3, the default DA3
    presets and COLMAP are scale-free)."""
    return "metres" if scene.source.get("metric") is True else "scene"


@dataclass(frozen=True)
class Direction:
    """A vector in a camera's frame: ``right`` (+x), ``up`` (−y), ``forward`` (+z)."""

    right: float
    up: float
    forward: float

    @classmethod
    def in_frame(cls, camera: Camera, vector_world: np.ndarray) -> Direction:
        local = camera.R.T @ np.asarray(vector_world, dtype=np.float64)
        return cls(float(local[0]), float(-local[1]), float(local[2]))

    def to_json(self) -> dict[str, float]:
        return {"right": self.right, "up": self.up, "forward": self.forward}


def _side(value: float, positive: str, negative: str, units: str) -> str:
    return f"{abs(value):.2f}{units} {positive if value >= 0 else negative}"


@dataclass(frozen=True)
class CameraPose:
    """Where ``camera`` stands and looks, seen from ``relative_to`` (see :func:`camera_pose`)."""

    camera: int
    relative_to: int
    position: Direction
    distance: float
    yaw: float
    pitch: float
    units: str

    def to_json(self) -> dict[str, Any]:
        return {
            "camera": self.camera,
            "relative_to": self.relative_to,
            "position": self.position.to_json(),
            "distance": self.distance,
            "yaw": self.yaw,
            "pitch": self.pitch,
            "units": self.units,
        }

    def sentence(self) -> str:
        """``Camera 2 is 1.30 to the right of camera 1 and 0.20 behind it, turned 40° to the
        left.`` (lengths in scene units unless metric)."""
        units = " m" if self.units == "metres" else ""
        where = self.position
        parts = [
            _side(where.right, "to the right of", "to the left of", units)
            + f" camera {self.relative_to}",
            _side(where.forward, "in front of it", "behind it", units),
        ]
        if abs(where.up) >= 0.05 * max(self.distance, 1e-12):
            parts.append(_side(where.up, "above it", "below it", units))
        if abs(self.yaw) < 0.5:
            turn = "facing the same way"
        else:
            turn = f"turned {abs(self.yaw):.0f}° to the {'right' if self.yaw > 0 else 'left'}"
        if abs(self.pitch) >= 1.0:
            sense = "more upward" if self.pitch > 0 else "more downward"
            turn += f", looking {abs(self.pitch):.0f}° {sense}"
        scale = "" if units else " (scene units)"
        return f"Camera {self.camera} is {', '.join(parts[:-1])} and {parts[-1]}, {turn}{scale}."


def camera_pose(scene: Scene, camera: int, relative_to: int) -> CameraPose:
    """``camera``'s position in ``relative_to``'s frame and its view direction relative to it.

    ``yaw`` > 0 when ``camera`` is turned to the right of ``relative_to``'s view direction (the
    signed difference of the two headings about gravity, the sense of ego azimuth); ``pitch`` >
    0 when it looks more upward (the difference of the two view directions' angles above the
    horizon).

    Raises:
        InvalidInputError: a camera number the scene does not have.
    """
    this, reference = scene.camera(camera), scene.camera(relative_to)
    offset = this.t - reference.t
    up = gravity_up(scene)
    return CameraPose(
        camera=camera,
        relative_to=relative_to,
        position=Direction.in_frame(reference, offset),
        distance=float(np.linalg.norm(offset)),
        yaw=heading_angle(reference.forward, this.forward, up),
        pitch=elevation_angle(this.forward, up) - elevation_angle(reference.forward, up),
        units=scene_units(scene),
    )


@dataclass(frozen=True)
class LocatedPoint:
    """A surface point the model pointed at in an input image (see :func:`locate`)."""

    point: str
    label: str | None
    camera: int
    pixel: tuple[float, float]
    position_world: tuple[float, float, float]
    distance: float
    direction: Direction
    extent: tuple[float, float, float] | None
    support: int
    units: str

    def to_json(self) -> dict[str, Any]:
        return {
            "point": self.point,
            "label": self.label,
            "camera": self.camera,
            "pixel": list(self.pixel),
            "position_world": list(self.position_world),
            "distance": self.distance,
            "direction": self.direction.to_json(),
            "extent": None if self.extent is None else list(self.extent),
            "support": self.support,
        }

    def sentence(self) -> str:
        units = " m" if self.units == "metres" else " scene units"
        name = f"{self.point} ({self.label})" if self.label else self.point
        d = self.direction
        return (
            f"{name} is {self.distance:.2f}{units} from camera {self.camera}: "
            f"{_side(d.right, 'right', 'left', '')}, {_side(d.up, 'up', 'down', '')}, "
            f"{_side(d.forward, 'forward', 'backward', '')} (unit direction in camera "
            f"{self.camera}'s frame); {self.support} point{'s' if self.support != 1 else ''}."
        )


def _to_pixels(value: float, size: int, name: str) -> float:
    if not is_number(value):  # the one check: a 400-digit int made math.isfinite overflow
        raise InvalidInputError(f"{name}: must be a number from 0 to {GROUNDING_SCALE}")
    if not 0 <= value <= GROUNDING_SCALE:
        raise InvalidInputError(
            f"{name}: {value:g} is outside the image; coordinates are 0 to {GROUNDING_SCALE} of "
            "its width and height (0 = left / top edge)"
        )
    # 0 → the left edge (-0.5 in pixel-centre coordinates), 1000 → the right edge.
    return value / GROUNDING_SCALE * size - 0.5


def _visible_points(
    scene: Scene, camera: Camera, rows: tuple[int, int], columns: tuple[int, int]
) -> np.ndarray:
    """Indices of the points a splat-1 render from ``camera`` shows in the pixel window
    ``rows`` x ``columns`` (the renderer's index buffer there, :func:`render.index_window`),
    sorted; distinct already, since each point is drawn at one pixel centre at most."""
    if rows[0] >= rows[1] or columns[0] >= columns[1]:
        return np.zeros(0, dtype=np.int64)  # a box too small to hold a pixel centre
    index = index_window(scene.points_by_axis, camera, rows, columns)
    return np.sort(index[index >= 0])


def locate(
    scene: Scene,
    camera: int,
    *,
    x: float | None = None,
    y: float | None = None,
    box: tuple[float, float, float, float] | None = None,
    label: str | None = None,
    name: str = "P1",
) -> LocatedPoint:
    """The scene point visible at a pixel (or in a box) of input image ``camera``.

    What a splat-1 render from that input camera shows there is taken (the nearest point wins,
    as in every render; :func:`_visible_points`); a box takes the median of the
    visible points in its central half and reports their extent (per world axis, max − min).
    Coordinates are 0–1000 of the image's width and height (:data:`GROUNDING_SCALE`).

    Raises:
        InvalidInputError: no such camera, coordinates outside the image, a pixel that shows
            background, or a box with fewer than :data:`MIN_SUPPORT` visible points.
    """
    anchor = scene.camera(camera)
    if (box is None) == (x is None or y is None):
        raise InvalidInputError("locate: give either x and y, or box=[x0, y0, x1, y1]")
    width, height = anchor.width, anchor.height
    if box is None:
        assert x is not None and y is not None
        u, v = _to_pixels(x, width, "x"), _to_pixels(y, height, "y")
        column, row = min(width - 1, max(0, round(u))), min(height - 1, max(0, round(v)))
        visible = _visible_points(scene, anchor, (row, row + 1), (column, column + 1))
        if len(visible) == 0:
            raise InvalidInputError(
                f"locate: camera {camera}'s image shows no surface at ({x:g}, {y:g}) (background "
                "or a hole in the reconstruction); point at an object"
            )
        indices = visible
        pixel = (float(x), float(y))
        extent: tuple[float, float, float] | None = None
    else:
        if len(box) != 4:
            raise InvalidInputError("box: expected [x0, y0, x1, y1]")
        x0, y0, x1, y1 = box
        left, right = sorted((_to_pixels(x0, width, "box x0"), _to_pixels(x1, width, "box x1")))
        top, bottom = sorted((_to_pixels(y0, height, "box y0"), _to_pixels(y1, height, "box y1")))
        # The central half of the box: its edges are most likely background or neighbours.
        cx, cy = (left + right) / 2, (top + bottom) / 2
        hw, hh = (right - left) / 4, (bottom - top) / 4
        rows = (max(0, math.ceil(cy - hh)), min(height, math.floor(cy + hh) + 1))
        columns = (max(0, math.ceil(cx - hw)), min(width, math.floor(cx + hw) + 1))
        indices = _visible_points(scene, anchor, rows, columns)
        if len(indices) < MIN_SUPPORT:
            raise InvalidInputError(
                f"locate: the box covers {len(indices)} visible point(s) in camera {camera}'s "
                f"image, fewer than {MIN_SUPPORT}; draw it around an object"
            )
        pixel = ((float(x0) + float(x1)) / 2, (float(y0) + float(y1)) / 2)
    points = scene.points[indices].astype(np.float64)
    if box is not None:
        span = points.max(axis=0) - points.min(axis=0)
        extent = (float(span[0]), float(span[1]), float(span[2]))
    position = median(points)  # NumPy's median without its first-call import of numpy.ma
    offset = position - anchor.t
    distance = float(np.linalg.norm(offset))
    unit = offset / distance if distance > 0 else offset
    return LocatedPoint(
        point=name,
        label=label,
        camera=camera,
        pixel=pixel,
        position_world=(float(position[0]), float(position[1]), float(position[2])),
        distance=distance,
        direction=Direction.in_frame(anchor, unit),
        extent=extent,
        support=len(indices),
        units=scene_units(scene),
    )


@dataclass(frozen=True)
class Place:
    """Something :func:`measure` measures from, to or towards: a located point (``"P2"``) or
    a camera (``"camera 3"``, whose position is its centre)."""

    name: str
    position_world: tuple[float, float, float]

    @classmethod
    def of_camera(cls, scene: Scene, number: int) -> Place:
        t = scene.camera(number).t
        return cls(f"camera {number}", (float(t[0]), float(t[1]), float(t[2])))

    @classmethod
    def of_point(cls, point: LocatedPoint) -> Place:
        return cls(point.point, point.position_world)

    @property
    def position(self) -> np.ndarray:
        return np.asarray(self.position_world, dtype=np.float64)


@dataclass(frozen=True)
class Measurement:
    """The distance and direction of ``to`` from ``origin`` (see :func:`measure`)."""

    origin: str
    to: str
    facing: str | None
    distance: float
    direction: Direction
    angle: float
    units: str

    def to_json(self) -> dict[str, Any]:
        return {
            "from": self.origin,
            "to": self.to,
            "facing": self.facing,
            "distance": self.distance,
            "direction": self.direction.to_json(),
            "angle": self.angle,
            "units": self.units,
        }

    def sentence(self) -> str:
        units = " m" if self.units == "metres" else " scene units"
        frame = (
            f"standing at {self.origin} facing {self.facing}"
            if self.facing
            else "in camera 1's frame"
        )
        side = "ahead" if abs(self.angle) < 1 else (
            f"{abs(self.angle):.0f}° to the {'right' if self.angle > 0 else 'left'}"
        )  # fmt: skip
        d = self.direction
        return (
            f"{self.to} is {self.distance:.2f}{units} from {self.origin}; {frame} it is {side} "
            f"(right {d.right:+.2f}, up {d.up:+.2f}, forward {d.forward:+.2f})."
        )


def measure(scene: Scene, origin: Place, to: Place, facing: Place | None = None) -> Measurement:
    """The distance from ``origin`` to ``to`` and the direction of ``to`` as seen from
    ``origin``: standing at ``origin`` looking at ``facing`` with gravity up when ``facing`` is
    given (VSI-Bench's "standing by the sofa, facing the TV, is the lamp to the left?"), else
    in camera 1's frame. ``angle``: the signed horizontal angle of ``to`` from the facing
    direction (camera 1's view direction without ``facing``), > 0 to the right.

    Raises:
        InvalidInputError: ``facing`` lies straight above or below ``origin`` (no heading), or
            two of the places coincide.
    """
    offset = to.position - origin.position
    distance = float(np.linalg.norm(offset))
    up = gravity_up(scene)
    if facing is None:
        first = scene.camera(1)
        direction = Direction.in_frame(first, offset)
        angle = heading_angle(first.forward, offset, up) if distance > 0 else 0.0
        return Measurement(origin.name, to.name, None, distance, direction, angle,
                           scene_units(scene))  # fmt: skip
    ahead = facing.position - origin.position
    flat = ahead - (ahead @ up) * up
    if np.linalg.norm(flat) < 1e-9:
        raise InvalidInputError(
            f"measure: {facing.name} is straight above or below {origin.name}, so facing it "
            "gives no direction; face something beside it"
        )
    forward = flat / np.linalg.norm(flat)
    right = np.cross(forward, up)
    direction = Direction(float(offset @ right), float(offset @ up), float(offset @ forward))
    angle = heading_angle(forward, offset, up) if distance > 0 else 0.0
    return Measurement(origin.name, to.name, facing.name, distance, direction, angle,
                       scene_units(scene))  # fmt: skip


@dataclass(frozen=True, eq=False)
class TopDownMap:
    """A gravity-aligned view of the scene from above (see :func:`top_down_map`)."""

    image: np.ndarray
    units_per_pixel: float
    camera: Camera
    units: str
    orientation: str = "camera 1 looks towards the top of the image; its right is the image's right"

    def to_json(self) -> dict[str, Any]:
        return {"units_per_pixel": self.units_per_pixel, "orientation": self.orientation}

    def sentence(self) -> str:
        units = "m" if self.units == "metres" else "scene units"
        return (
            f"Top-down map: {self.orientation}; 1 pixel = {self.units_per_pixel:.3g} {units}; "
            "input cameras are numbered frustums, named points are red crosses."
        )


_MAP_DISTANCE = 1000.0
"""The map camera stands this many scene sizes above the scene: a pinhole that far away is
orthographic to within 0.2 % of scale across the scene's height."""


def _nice_length(target: float) -> float:
    """1, 2 or 5 times a power of ten, at most ``target``."""
    power = 10.0 ** math.floor(math.log10(target))
    return max(step * power for step in (1.0, 2.0, 5.0) if step * power <= target)


def top_down_map(scene: Scene, points: Sequence[Place] = (), size: int = 512) -> TopDownMap:
    """The scene from above, gravity up (:func:`~think3d.geometry.gravity_up`), oriented so
    that camera 1's heading points to the top of the image: every input camera as a numbered
    frustum (camera 1 highlighted), every named point (``points``, e.g.
    ``Place.of_point(located)``) as a labelled cross, a scale bar.

    What lies higher than the highest input camera by more than a tenth of the scene's radius
    (a ceiling) is cut away, so rooms are seen into. ``units_per_pixel`` holds at the height
    of that cut (within 0.2 % everywhere below it).
    """
    if not 64 <= size <= MAX_RENDER_SIDE:
        raise InvalidInputError(f"size: must be 64 to {MAX_RENDER_SIDE}, got {size}")
    up = gravity_up(scene)
    first = scene.camera(1)
    heading = first.forward - (first.forward @ up) * up
    if np.linalg.norm(heading) < 1e-6:  # camera 1 looks straight down: its image top instead
        heading = first.up - (first.up @ up) * up
    heading = heading / np.linalg.norm(heading)
    image_down, forward = -heading, -up
    right = np.cross(image_down, forward)
    rotation = np.stack([right, image_down, forward], axis=1)
    ceiling = max(float(camera.t @ up) for camera in scene.cameras) + 0.1 * scene.radius
    sample = scene.stats_sample.astype(np.float64)
    kept = sample[sample @ up <= ceiling]
    places = np.vstack([kept, np.stack([c.t for c in scene.cameras])])
    across, along = places @ right, places @ image_down
    middle = np.array([(across.min() + across.max()) / 2, (along.min() + along.max()) / 2])
    half = 1.08 * max(across.max() - across.min(), along.max() - along.min(), 1e-6) / 2
    height = _MAP_DISTANCE * (half + scene.radius)
    position = right * middle[0] + image_down * middle[1] + up * (ceiling + height)
    focal = (size / 2) / half * height
    K = np.array([[focal, 0.0, size / 2 - 0.5], [0.0, focal, size / 2 - 0.5], [0.0, 0.0, 1.0]])
    camera = Camera(K=K, R=rotation, t=position, width=size, height=size)
    options = RenderOptions(
        near=height,  # the ceiling cut: nothing above it is drawn
        point_size=1.5 * scene.point_spacing,
        max_splat=max(9, size // 48),
    )
    image = render_scene(scene, camera, render_options=options).image
    image = np.ascontiguousarray(image)
    draw_camera_glyphs(image, scene, camera, anchor=1)
    for point in points:
        (u, v), _ = (value[0] for value in camera.project(np.array([point.position_world])))
        draw_marker(image, point.name, float(u), float(v))
    units_per_pixel = half / (size / 2)
    units = scene_units(scene)
    bar = _nice_length(0.25 * size * units_per_pixel)
    label = f"{bar:g} {'m' if units == 'metres' else 'units'}"
    draw_scale_bar(image, bar / units_per_pixel, label)
    return TopDownMap(image=image, units_per_pixel=units_per_pixel, camera=camera, units=units)
