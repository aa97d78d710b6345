"""View geometry: the incremental rotation ΔR(α, β) and the global and ego view cameras.

Every function returns a plain :class:`~think3d.scene.Camera`; rendering it is the renderer's
job. The formulas are written once in ``docs/conventions.md``; this module implements them.

Convention:
    Angles are in degrees, measured in the *anchor camera's* frame (OpenCV: x right, y down,
    z forward). ``ΔR(α, β) = R_y(α) @ R_x(β)`` read as a camera motion: yaw right by α about
    the anchor's vertical axis, then pitch up by β about the (yawed) right axis. Its third
    column, the new viewing direction in anchor coordinates, is
    ``(cos β sin α, −sin β, cos β cos α)``; ``ΔR(0, 0) = I``.

    * ego: the camera stays at ``t_i`` and turns: ``R = R_i ΔR(α, β)``. α > 0 turns right,
      β > 0 looks up, β = 90 looks straight up (paper Eq. 4).
    * global: the scene rotates about its robust center ``c`` (paper Eq. 3) with the scene
      rotation ``ΔR_scene = R_i ΔR(−α, −β)ᵀ R_i ᵀ``; we render it as the equivalent orbit of the
      camera, ``R = R_i ΔR(−α, −β)``, ``t = c + R_i ΔR(−α, −β) R_iᵀ (t_i − c)``. α > 0 moves the
      viewpoint to the anchor's right (the scene is seen from further right), β > 0 moves it
      up (β = 90 is top-down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from think3d.errors import InvalidInputError
from think3d.limits import MAX_RENDER_SIDE, echo
from think3d.scene import Camera, Scene, quantile

__all__ = [
    "AZIMUTH_RANGE",
    "ELEVATION_RANGE",
    "View",
    "ViewMode",
    "ViewOptions",
    "delta_rotation",
    "ego_camera",
    "elevation_angle",
    "global_camera",
    "global_scene_rotation",
    "gravity_up",
    "heading_angle",
    "look_at",
    "make_view",
    "output_size",
    "scene_anchor",
    "validate_angles",
]

ViewMode = Literal["global", "ego"]
AZIMUTH_RANGE = (-180.0, 180.0)
ELEVATION_RANGE = (-90.0, 90.0)


@dataclass(frozen=True)
class ViewOptions:
    """How view cameras are built from an anchor.

    Args:
        zoom: global mode: the scene is scaled by ``zoom`` about its center (paper ``s``);
            > 1 brings the camera closer. Applied after the back-off.
        back_off: global mode: move the camera back along its optical axis until
            ``fit_fraction`` of the points project inside the image. Rooms often surround the
            anchor camera, and a pure orbit would then sit inside the scene. ``False`` is the
            paper-literal Eq. 3.
        fit_fraction: share of points (of a deterministic sample) that must fit, in (0, 1].
        ego_fov_deg: ego mode: horizontal field of view of the virtual pinhole camera, so the
            turned camera sees a wide cone; ``None`` keeps the anchor's own intrinsics.
        center: global mode: the orbit center, ``"median"`` (per-axis median, robust to
            outliers: ours) or ``"mean"`` (the centroid, as paper Eq. 3 defines ``c``).

    :meth:`paper` gives the paper-literal views: Eq. 3 about the mean, no back-off (hence no
    cutaway), and Eq. 4 with the anchor's own intrinsics.
    """

    zoom: float = 1.0
    back_off: bool = True
    fit_fraction: float = 0.9
    ego_fov_deg: float | None = 110.0
    center: Literal["median", "mean"] = "median"

    @classmethod
    def paper(cls, zoom: float = 1.0) -> ViewOptions:
        """The paper's views: Eq. 3 about the centroid, no back-off, Eq. 4 with ``K_i``."""
        return cls(zoom=zoom, back_off=False, ego_fov_deg=None, center="mean")

    @classmethod
    def preset(
        cls,
        name: str,
        *,
        zoom: float = 1.0,
        back_off: bool = True,
        ego_fov_deg: float | None = 110.0,
    ) -> ViewOptions:
        """The views of a preset: ``"ours"`` with its fine options, or ``"paper"`` (Eq. 3/4
        exactly: :meth:`paper` with ``zoom``; ``back_off`` and ``ego_fov_deg`` do not apply)."""
        if name == "paper":
            return cls.paper(zoom=zoom)
        if name != "ours":
            raise InvalidInputError(f"view preset: {name!r}; use 'ours' or 'paper'")
        return cls(zoom=zoom, back_off=back_off, ego_fov_deg=ego_fov_deg)

    @property
    def is_paper(self) -> bool:
        """Deprecated (unused): compare with :meth:`paper` instead."""
        from think3d._deprecation import warn_renamed

        warn_renamed("ViewOptions.is_paper", "options == ViewOptions.paper(options.zoom)")
        return not self.back_off and self.ego_fov_deg is None and self.center == "mean"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.zoom) and self.zoom > 0):
            raise InvalidInputError(f"zoom: must be a positive number, got {self.zoom}")
        if not 0 < self.fit_fraction <= 1:
            raise InvalidInputError(f"fit_fraction: must be in (0, 1], got {self.fit_fraction}")
        if self.center not in ("median", "mean"):
            raise InvalidInputError(f"center: {self.center!r}; use 'median' or 'mean'")
        if self.ego_fov_deg is not None and not 1 <= self.ego_fov_deg <= 170:
            raise InvalidInputError(
                f"ego_fov_deg: must be within [1, 170] degrees (or None), got {self.ego_fov_deg}"
            )


def validate_angles(azimuth: float, elevation: float) -> tuple[float, float]:
    """Check that the angles are finite and in range; returns them as floats.

    Raises:
        InvalidInputError: azimuth outside [−180, 180] or elevation outside [−90, 90]; angles
            are rejected rather than silently clamped.
    """
    for name, value, (low, high) in (
        ("azimuth", azimuth, AZIMUTH_RANGE),
        ("elevation", elevation, ELEVATION_RANGE),
    ):
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise InvalidInputError(f"{name}: expected a number of degrees, got {echo(value)}")
        # Compared before any float(): 10**400 is an int no float can hold.
        if not (low <= value <= high):  # also False for NaN
            raise InvalidInputError(
                f"{name}: {echo(value)} is out of range; use degrees in [{low:g}, {high:g}]"
            )
    return float(azimuth), float(elevation)


def _rotation_y(degrees: float) -> np.ndarray:
    # Positive angle turns +z (forward) towards +x (right): a right turn seen from above.
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rotation_x(degrees: float) -> np.ndarray:
    # Positive angle turns +z (forward) towards −y (up), since y points down in OpenCV.
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def delta_rotation(azimuth: float, elevation: float) -> np.ndarray:
    """ΔR(α, β) in the anchor camera's frame.

    Args:
        azimuth: α in degrees; positive yaws the viewing direction to the right.
        elevation: β in degrees; positive pitches the viewing direction up.

    Returns:
        delta_R: ``(3, 3)`` float64 proper rotation, ``R_y(α) @ R_x(β)``.

    Convention:
        ``delta_rotation(90, 0) @ [0, 0, 1] = [1, 0, 0]`` (forward becomes right) and
        ``delta_rotation(0, 90) @ [0, 0, 1] = [0, −1, 0]`` (forward becomes up).
    """
    return _rotation_y(azimuth) @ _rotation_x(elevation)


def look_at(
    eye: np.ndarray, target: np.ndarray, world_down: tuple[float, float, float] = (0.0, 1.0, 0.0)
) -> np.ndarray:
    """Camera-to-world rotation of a camera at ``eye`` looking at ``target``.

    Args:
        eye: camera center, ``(3,)``.
        target: a point on the optical axis, ``(3,)``.
        world_down: the world direction that should appear downwards in the image, ``(3,)``.

    Returns:
        R: ``(3, 3)`` float64 whose columns are right (x), down (y), forward (z).
    """
    forward = np.asarray(target, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
    down = np.asarray(world_down, dtype=np.float64)
    right = np.cross(down, forward)
    if np.linalg.norm(forward) == 0 or np.linalg.norm(right) < 1e-9 * np.linalg.norm(forward):
        raise InvalidInputError("look_at: eye equals target, or the view is along world_down")
    forward /= np.linalg.norm(forward)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(forward, right), forward], axis=1)


def global_scene_rotation(anchor: Camera, azimuth: float, elevation: float) -> np.ndarray:
    """The world-frame scene rotation ΔR of paper Eq. 3 for a global view.

    ``x' = s ΔR (x − c) + c`` rendered with the anchor camera shows the same image as the
    orbit camera returned by :func:`global_camera` (with the back-off off).

    Returns:
        delta_R_world: ``(3, 3)`` float64.
    """
    orbit = delta_rotation(-azimuth, -elevation)
    return anchor.R @ orbit.T @ anchor.R.T


def output_size(width: int, height: int, long_side: int) -> tuple[int, int]:
    """The ``(width, height)`` with the given long side and the aspect of ``width x height``."""
    if not 1 <= long_side <= MAX_RENDER_SIDE:
        raise InvalidInputError(
            f"size: the long side must be 1 to {MAX_RENDER_SIDE} pixels, got {echo(long_side)}"
        )
    scale = long_side / max(width, height)
    return max(1, round(width * scale)), max(1, round(height * scale))


def _size(anchor: Camera, size: object) -> tuple[int, int]:
    """``(width, height)`` of an output: a long side (int) or a pair of ints, each 1 to
    :data:`~think3d.limits.MAX_RENDER_SIDE` (100,000 px would allocate tens of GiB)."""
    if isinstance(size, int | np.integer) and not isinstance(size, bool):
        return output_size(anchor.width, anchor.height, int(size))
    pair = tuple(size) if isinstance(size, tuple | list) else ()
    if len(pair) != 2 or not all(
        isinstance(v, int | np.integer) and not isinstance(v, bool) for v in pair
    ):
        raise InvalidInputError(
            f"size: expected a long side or (width, height) in pixels, got {echo(size)}"
        )
    if not all(1 <= v <= MAX_RENDER_SIDE for v in pair):
        raise InvalidInputError(
            f"size: width and height must be 1 to {MAX_RENDER_SIDE} pixels, got {echo(size)}"
        )
    return int(pair[0]), int(pair[1])


def ego_camera(
    anchor: Camera,
    azimuth: float,
    elevation: float,
    size: tuple[int, int],
    *,
    fov_deg: float | None = 110.0,
) -> Camera:
    """The ego view: the anchor camera turned in place (paper Eq. 4).

    Args:
        anchor: the anchor camera ``C_i``.
        azimuth: α in degrees; > 0 turns right.
        elevation: β in degrees; > 0 looks up.
        size: output ``(width, height)``.
        fov_deg: horizontal field of view of the virtual camera (square pixels, principal
            point at the image center); ``None`` keeps the anchor's intrinsics.

    Returns:
        A camera at ``anchor.t`` with rotation ``anchor.R @ ΔR(α, β)``.
    """
    width, height = size
    rotation = anchor.R @ delta_rotation(azimuth, elevation)
    if fov_deg is None:
        return Camera(
            K=anchor.K, R=rotation, t=anchor.t, width=anchor.width, height=anchor.height
        ).resized(width, height)
    # A wider lens than the photo's: a turned camera with the photo's narrow lens often sees
    # only a wall; 110° shows what is beside the camera, as a person turning their head would.
    focal = (width / 2) / math.tan(math.radians(fov_deg) / 2)
    K = np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0, 0, 1.0]])
    return Camera(K=K, R=rotation, t=anchor.t, width=width, height=height)


@dataclass(frozen=True)
class View:
    """A camera to render with and the depth below which points are cut away.

    Args:
        camera: a plain :class:`~think3d.scene.Camera`.
        near: points with camera z below this are not drawn; ``None`` is the renderer's
            default near plane. Global views that back off cut away what lies between the
            camera and its orbit position (a cutaway, as in a doll's house), so that a wall
            behind the orbit position does not cover the view like a screen door.
    """

    camera: Camera
    near: float | None = None


def global_camera(
    anchor: Camera,
    center: np.ndarray,
    azimuth: float,
    elevation: float,
    size: tuple[int, int],
    *,
    zoom: float = 1.0,
    fit_points: np.ndarray | None = None,
    fit_fraction: float = 0.9,
) -> View:
    """The global view: the anchor camera orbiting the scene center (paper Eq. 3).

    Args:
        anchor: the anchor camera ``C_i``; its intrinsics are kept (rescaled to ``size``).
        center: orbit center ``c`` in world coordinates, ``(3,)``.
        azimuth: α in degrees; > 0 shows the scene from further to the anchor's right.
        elevation: β in degrees; > 0 shows it from above, 90 is top-down.
        size: output ``(width, height)``.
        zoom: the paper's ``s``: the scene is scaled by ``s`` about ``center``, which we render
            as the camera (and its cutaway plane) moving to ``1/s`` of its distance.
        fit_points: if given, ``(M, 3)`` world points; the camera is moved back along its
            optical axis (never forward) until ``fit_fraction`` of them project inside the
            image in front of the camera, and what lies behind the orbit position is cut away
            (``View.near``). ``None`` is the paper-literal orbit.
        fit_fraction: share of ``fit_points`` that must fit.

    Returns:
        The orbit :class:`View` of the untransformed scene.
    """
    center = np.asarray(center, dtype=np.float64)
    # Eq. 3 rotates the scene by ΔR in the anchor's frame; we move the camera by the inverse
    # instead (negated angles), which renders the same image of an unmoved scene: azimuth > 0
    # then takes the camera to the anchor's right, so the scene is seen from further right.
    orbit_world = anchor.R @ delta_rotation(-azimuth, -elevation) @ anchor.R.T
    rotation = orbit_world @ anchor.R
    position = center + orbit_world @ (anchor.t - center)
    camera = Camera(
        K=anchor.K, R=rotation, t=position, width=anchor.width, height=anchor.height
    ).resized(*size)
    distance = 0.0
    if fit_points is not None and len(fit_points) > 0:
        distance = _back_off_distance(camera, fit_points, fit_fraction)
        position = position - distance * camera.forward
    position = center + (position - center) / zoom
    camera = Camera(K=camera.K, R=rotation, t=position, width=camera.width, height=camera.height)
    # Backing off widens the view but must not add occluders: what lies behind the orbit
    # position (a room's near wall) is cut away, so the camera sees what the paper-literal
    # orbit camera has in front of it, with more context around it. Zoom scales the camera
    # and that plane together about the center, as Eq. 3 scales the scene.
    return View(camera=camera, near=distance / zoom if distance > 0 else None)


def gravity_up(scene: Scene) -> np.ndarray:
    """The scene's estimated "up" (against gravity), ``(3,)`` unit, world frame: the mean of the
    input cameras' up directions (people hold cameras roughly level, so their tilts average
    out); camera 1's up when the mean vanishes. A reconstruction has no other gravity cue."""
    up = np.mean([camera.up for camera in scene.cameras], axis=0)
    if np.linalg.norm(up) < 1e-9:
        up = scene.camera(1).up
    return np.asarray(up / np.linalg.norm(up), dtype=np.float64)


def heading_angle(reference: np.ndarray, direction: np.ndarray, up: np.ndarray) -> float:
    """Signed angle in degrees from ``reference`` to ``direction`` about ``up``, both projected
    onto the horizontal plane; > 0 when ``direction`` lies to the right of ``reference``
    (looking along it with ``up`` up; the sense of ego azimuth). 0 when either is vertical."""
    up = up / np.linalg.norm(up)
    flat_ref = reference - (reference @ up) * up
    flat_dir = direction - (direction @ up) * up
    if np.linalg.norm(flat_ref) < 1e-12 or np.linalg.norm(flat_dir) < 1e-12:
        return 0.0
    right = np.cross(flat_ref, up)  # OpenCV: forward × up = right
    sideways = flat_dir @ right / np.linalg.norm(right)
    ahead = flat_dir @ flat_ref / np.linalg.norm(flat_ref)
    return float(np.degrees(np.arctan2(sideways, ahead)))


def elevation_angle(direction: np.ndarray, up: np.ndarray) -> float:
    """Degrees of ``direction`` above the horizontal plane (negative below)."""
    unit = direction / np.linalg.norm(direction)
    return float(np.degrees(np.arcsin(np.clip(unit @ (up / np.linalg.norm(up)), -1.0, 1.0))))


def scene_anchor(scene: Scene) -> Camera:
    """A camera tied to no input camera: the "3D reconstruction only" row of Table 3.

    Its frame comes from the scene itself: *up* is the mean of the input cameras' up
    directions (the only gravity cue a reconstruction has), and it looks horizontally along
    the cloud's shorter horizontal principal axis (across the scene, so that its longer extent
    spans the image), from one scene radius behind the center. Of the two opposite viewing
    directions it takes the one closer to the cameras' mean forward direction. Intrinsics and
    image size are camera 1's (a lens, not a pose). Orbits and the back-off then work as for any
    anchor.

    Returns:
        A :class:`~think3d.scene.Camera` whose rotation is not any input camera's.
    """
    up = gravity_up(scene)
    centered = scene.stats_sample.astype(np.float64) - scene.center
    horizontal = centered - np.outer(centered @ up, up)
    _, vectors = np.linalg.eigh(horizontal.T @ horizontal)  # ascending eigenvalues
    # The smallest eigenvector is ``up`` itself (no variance left along it); the next one is
    # the shorter horizontal axis.
    candidates = [v for v in vectors.T if abs(v @ up) < 0.5]
    forward = candidates[0] if candidates else np.cross(up, [1.0, 0.0, 0.0])
    forward = forward - (forward @ up) * up
    if np.linalg.norm(forward) < 1e-9:
        forward = np.cross(up, [0.0, 0.0, 1.0])
    forward = forward / np.linalg.norm(forward)
    mean_forward = np.mean([camera.forward for camera in scene.cameras], axis=0)
    if forward @ mean_forward < 0:
        forward = -forward
    down = -up
    right = np.cross(down, forward)
    rotation = np.stack([right, down, forward], axis=1)
    first = scene.camera(1)
    position = scene.center - scene.radius * forward
    return Camera(K=first.K, R=rotation, t=position, width=first.width, height=first.height)


def _back_off_distance(camera: Camera, points_world: np.ndarray, fraction: float) -> float:
    """Smallest backward move along the optical axis that fits ``fraction`` of the points.

    A point at camera coordinates (x, y, z) fits after moving back by b when
    ``x / (z + b)`` lies within ``[−cx − 0.5, W − 0.5 − cx] / fx`` (likewise for y) and
    ``z + b`` exceeds a small near distance; each bound gives a minimal b per point.
    """
    points_cam = camera.world_to_camera(points_world)
    x, y, z = points_cam[:, 0], points_cam[:, 1], points_cam[:, 2]
    fx, fy = camera.K[0, 0], camera.K[1, 1]
    cx, cy = camera.K[0, 2], camera.K[1, 2]
    slope_right, slope_left = (camera.width - 0.5 - cx) / fx, (cx + 0.5) / fx
    slope_down, slope_up = (camera.height - 0.5 - cy) / fy, (cy + 0.5) / fy
    # Per axis on 1-D views: np.ptp(axis=0) of an (M, 3) array is ten times slower.
    spread = max(float(np.ptp(axis)) for axis in (x, y, z)) or 1.0
    needed = np.maximum.reduce(
        [
            np.where(x > 0, x / slope_right, -x / slope_left) - z,
            np.where(y > 0, y / slope_down, -y / slope_up) - z,
            1e-3 * spread - z,
        ]
    )
    # A quantile, not the maximum: a few outlying points (sky, reflections) would otherwise push
    # the camera so far back that the scene shrinks to a dot.
    return max(0.0, quantile(needed, fraction))


def make_view(
    scene: Scene,
    camera: int | Camera,
    mode: ViewMode,
    azimuth: float,
    elevation: float,
    size: int | tuple[int, int] = 512,
    *,
    view_options: ViewOptions | None = None,
) -> View:
    """The view of a ``render_view(camera, mode, azimuth, elevation)`` call.

    Args:
        scene: the reconstructed scene.
        camera: the anchor: an input camera's number (counted from 1) or a camera of its own
            (e.g. :func:`scene_anchor`).
        mode: ``"global"`` (orbit the scene center) or ``"ego"`` (turn in place).
        azimuth: degrees in [−180, 180].
        elevation: degrees in [−90, 90].
        size: the output's long side (aspect of the anchor camera) or ``(width, height)``.
        view_options: see :class:`ViewOptions`.

    Raises:
        InvalidInputError: unknown mode, camera number or out-of-range angle.
    """
    anchor = camera if isinstance(camera, Camera) else scene.camera(camera)
    options = view_options or ViewOptions()
    azimuth, elevation = validate_angles(azimuth, elevation)
    dims = _size(anchor, size)
    if mode == "ego":
        return View(ego_camera(anchor, azimuth, elevation, dims, fov_deg=options.ego_fov_deg))
    if mode == "global":
        return global_camera(
            anchor,
            scene.centroid if options.center == "mean" else scene.center,
            azimuth,
            elevation,
            dims,
            zoom=options.zoom,
            fit_points=scene.fit_sample if options.back_off else None,
            fit_fraction=options.fit_fraction,
        )
    raise InvalidInputError(f"mode: {mode!r} is not a view mode; use 'global' or 'ego'")
