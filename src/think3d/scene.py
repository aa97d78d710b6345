"""Cameras and scenes: the data every other part of think3d passes around.

Convention:
    Cameras use the OpenCV frame: x right, y down, z forward. A :class:`Camera` holds its
    intrinsics ``K`` in pixels for its own ``width`` x ``height`` image, the camera-to-world
    rotation ``R`` and the camera center ``t`` in world coordinates, so that
    ``point_world = R @ point_cam + t``. Integer pixel coordinates are pixel *centers*
    (pixel ``(0, 0)`` spans ``[-0.5, 0.5)²``). Cameras are numbered from 1 towards users;
    ``Scene.cameras`` is a 0-based tuple. See ``docs/conventions.md``.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from think3d._checks import check_array
from think3d._json import parse_json
from think3d.errors import InvalidInputError, SceneFileError
from think3d.limits import MAX_SCENE_POINTS, echo
from think3d.scene_io import (
    SCENE_FORMAT_VERSION,
    read_scene_arrays,
    write_cameras_json,
    write_ply,
    write_scene_arrays,
)

__all__ = ["SCENE_FORMAT_VERSION", "Camera", "Scene", "load_scene", "scene_from_rgbd"]

_ROTATION_TOLERANCE = 1e-3
# Cap on the points used for robust statistics (center, fit); a fixed stride keeps it exact and
# deterministic while costing a few milliseconds on millions of points.
_STATS_SAMPLE = 200_000
_FIT_SAMPLE = 5_000


def median(values: np.ndarray) -> np.ndarray:
    """``np.median(values, axis=0)`` of finite values, computed the same way (a partition, then
    the mean of the middle one or two), without the 20 ms import of ``numpy.ma`` that
    ``np.median`` does on its first call: the first frame of a process is waited for."""
    values = np.asarray(values)
    half = len(values) // 2
    if len(values) % 2:
        return np.mean(np.partition(values, half, axis=0)[half : half + 1], axis=0)
    middle = np.partition(values, [half - 1, half], axis=0)[half - 1 : half + 1]
    return np.mean(middle, axis=0)


def quantile(values: np.ndarray, q: float) -> float:
    """``np.quantile(values, q)`` of 1-D finite float64 values (the default "linear" method,
    computed as NumPy does, to the bit), without its first-call import of ``numpy.ma``."""
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    virtual = (len(values) - 1) * np.float64(q)
    below = int(np.floor(virtual))
    above = min(below + 1, len(values) - 1)
    if virtual >= len(values) - 1:
        below = above = len(values) - 1
    ordered = np.partition(values, sorted({below, above}))
    low, high = ordered[below], ordered[above]
    gamma = virtual - below
    difference = high - low
    # NumPy's _lerp: from the nearer end, so that the result is exact at gamma 0 and 1.
    return float(high - difference * (1 - gamma) if gamma >= 0.5 else low + difference * gamma)


def pack_rgb(colors: np.ndarray) -> np.ndarray:
    """``(N, 3)`` uint8 RGB to ``(N,)`` uint32 ``r | g << 8 | b << 16``, the renderer's color
    layout."""
    colors = np.asarray(colors, dtype=np.uint8)
    packed = colors[:, 0].astype(np.uint32)
    packed |= colors[:, 1].astype(np.uint32) << np.uint32(8)
    packed |= colors[:, 2].astype(np.uint32) << np.uint32(16)
    return packed


def _frozen(array: np.ndarray) -> np.ndarray:
    # Read-only: scenes are shared between threads (evaluation) and cached (MCP, RL); a
    # caller writing into one would silently change every other user's renders.
    array = np.ascontiguousarray(array)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera in the OpenCV frame.

    Args:
        K: intrinsics in pixels for a ``width`` x ``height`` image, ``(3, 3)`` float64.
        R: camera-to-world rotation (columns are the camera's x/right, y/down, z/forward axes
            in world coordinates), ``(3, 3)`` float64, a proper rotation.
        t: camera center in world coordinates, ``(3,)`` float64.
        width: image width in pixels.
        height: image height in pixels.

    Convention:
        ``point_world = R @ point_cam + t``; pixel ``u = fx * x / z + cx``, ``v = fy * y / z + cy``
        with integer ``(u, v)`` at pixel centers.
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        K = check_array("K", np.asarray(self.K, dtype=np.float64), (3, 3))
        R = check_array("R", np.asarray(self.R, dtype=np.float64), (3, 3))
        t = check_array("t", np.asarray(self.t, dtype=np.float64), (3,))
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InvalidInputError(f"K: focal lengths must be positive, got {K[0, 0]}, {K[1, 1]}")
        # np.allclose's tolerances, written out: allclose costs more than the whole check.
        last_row_ok = abs(K[2, 0]) <= 1e-8 and abs(K[2, 1]) <= 1e-8 and abs(K[2, 2] - 1) <= 1.001e-5
        if not last_row_ok or K[1, 0] != 0.0:
            raise InvalidInputError(f"K: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K}")
        orthogonality = float(np.abs(R.T @ R - np.eye(3)).max())
        if orthogonality > _ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
            raise InvalidInputError(
                f"R: not a proper rotation (|RᵀR - I| = {orthogonality:.2e}, det = "
                f"{np.linalg.det(R):.3f}); pass the camera-to-world rotation"
            )
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise InvalidInputError(
                f"width/height: must be positive, got {self.width}x{self.height}"
            )
        object.__setattr__(self, "K", _frozen(K))
        object.__setattr__(self, "R", _frozen(R))
        object.__setattr__(self, "t", _frozen(t))
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @classmethod
    def from_c2w(cls, K: np.ndarray, c2w: np.ndarray, width: int, height: int) -> Camera:
        """Build a camera from a ``(4, 4)`` camera-to-world matrix."""
        c2w = check_array("c2w", np.asarray(c2w, dtype=np.float64), (4, 4))
        return cls(K=K, R=c2w[:3, :3], t=c2w[:3, 3], width=width, height=height)

    @property
    def c2w(self) -> np.ndarray:
        """Camera-to-world matrix, ``(4, 4)`` float64."""
        matrix = np.eye(4)
        matrix[:3, :3] = self.R
        matrix[:3, 3] = self.t
        return matrix

    @property
    def w2c(self) -> np.ndarray:
        """World-to-camera matrix, ``(4, 4)`` float64."""
        matrix = np.eye(4)
        matrix[:3, :3] = self.R.T
        matrix[:3, 3] = -self.R.T @ self.t
        return matrix

    @property
    def right(self) -> np.ndarray:
        """The camera's +x axis (image right) in world coordinates, ``(3,)``."""
        return self.R[:, 0].copy()

    @property
    def up(self) -> np.ndarray:
        """The camera's up direction (−y) in world coordinates, ``(3,)``."""
        return -self.R[:, 1]

    @property
    def forward(self) -> np.ndarray:
        """The optical axis (+z) in world coordinates, ``(3,)``."""
        return self.R[:, 2].copy()

    def world_to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """Map world points into this camera's frame.

        Args:
            points_world: ``(N, 3)`` float.

        Returns:
            points_cam: ``(N, 3)`` float64, ``R.T @ (p - t)``.
        """
        points_world = check_array("points_world", points_world, ("N", 3), finite=False)
        return (points_world - self.t) @ self.R

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixel coordinates.

        Args:
            points_world: ``(N, 3)`` float.

        Returns:
            uv: ``(N, 2)`` float64 pixel coordinates (NaN-free only where ``depth > 0``).
            depth: ``(N,)`` float64 z in the camera frame.
        """
        points_cam = self.world_to_camera(points_world)
        depth = points_cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = points_cam[:, :2] / depth[:, None] * self.K[[0, 1], [0, 1]] + self.K[:2, 2]
        return uv, depth

    def resized(self, width: int, height: int) -> Camera:
        """The same camera for an image of ``width`` x ``height`` pixels.

        The focal lengths are scaled by one factor, ``min(width / self.width, height /
        self.height)``, so nothing is stretched; when the aspect ratio changes, the anchor's
        whole field of view stays visible and the extra margin is split evenly.
        """
        scale = min(width / self.width, height / self.height)
        K = self.K.copy()
        K[0, 0] *= scale
        K[1, 1] *= scale
        K[0, 1] *= scale
        # Pixel centers sit at integers: the image edge is at -0.5, so scale about it.
        K[0, 2] = (K[0, 2] + 0.5) * scale - 0.5 + (width - self.width * scale) / 2
        K[1, 2] = (K[1, 2] + 0.5) * scale - 0.5 + (height - self.height * scale) / 2
        return Camera(K=K, R=self.R, t=self.t, width=width, height=height)

    def to_json(self, number: int) -> dict[str, Any]:
        """A JSON-ready description; ``number`` is the 1-based camera number."""
        return {
            "number": number,
            "width": self.width,
            "height": self.height,
            "K": self.K.tolist(),
            "c2w": self.c2w.tolist(),
            "center": self.t.tolist(),
            "forward": self.forward.tolist(),
        }


@dataclass(frozen=True, eq=False)
class Scene:
    """A colored point cloud and the cameras of the images it was made from.

    Args:
        points: world positions, ``(N, 3)`` float32, N ≥ 1, finite.
        colors: RGB colors, ``(N, 3)`` uint8.
        cameras: one :class:`Camera` per input image, in input order (camera ``k`` is
            ``cameras[k - 1]``), at least one.
        conf: per-point confidence, ``(N,)`` float16, or ``None`` where unknown.
        source: JSON-serialisable metadata (backend, weights id, settings, image hashes).
    """

    points: np.ndarray
    colors: np.ndarray
    cameras: tuple[Camera, ...]
    conf: np.ndarray | None = None
    source: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        dims: dict[str, int] = {}
        points = check_array("points", self.points, ("N", 3), dims=dims)
        if points.shape[0] == 0:
            raise InvalidInputError("points: the point cloud is empty (N = 0)")
        colors = check_array("colors", self.colors, ("N", 3), dims=dims)
        if colors.dtype != np.uint8:
            if colors.dtype.kind not in "ui" or colors.min() < 0 or colors.max() > 255:
                raise InvalidInputError(
                    f"colors: expected uint8 RGB in 0..255, got dtype {colors.dtype}"
                )
            colors = colors.astype(np.uint8)
        conf = self.conf
        if conf is not None:
            conf = check_array("conf", conf, ("N",), dims=dims).astype(np.float16)
        cameras = tuple(self.cameras)
        if not cameras:
            raise InvalidInputError("cameras: a scene needs at least one camera")
        for index, camera in enumerate(cameras):
            if not isinstance(camera, Camera):
                raise InvalidInputError(f"cameras[{index}]: expected a Camera, got {camera!r}")
        try:
            source = json.loads(json.dumps(dict(self.source)))
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"source: metadata must be JSON-serialisable ({exc})") from exc
        object.__setattr__(self, "points", _frozen(points.astype(np.float32, copy=False)))
        object.__setattr__(self, "colors", _frozen(colors))
        object.__setattr__(self, "conf", None if conf is None else _frozen(conf))
        object.__setattr__(self, "cameras", cameras)
        object.__setattr__(self, "source", source)

    def with_source(self, source: Mapping[str, Any]) -> Scene:
        """The same points and cameras with other metadata (the arrays are shared, not copied:
        they are read-only)."""
        return Scene(self.points, self.colors, self.cameras, self.conf, source)

    @property
    def num_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def num_cameras(self) -> int:
        return len(self.cameras)

    def camera(self, number: int) -> Camera:
        """Camera ``number``, counted from 1 as in every prompt, caption and file."""
        if isinstance(number, bool) or not isinstance(number, int | np.integer):
            raise InvalidInputError(f"camera: expected an integer 1..{self.num_cameras}")
        if not 1 <= number <= self.num_cameras:
            raise InvalidInputError(
                f"camera: {echo(number)} is out of range; this scene has cameras "
                f"1..{self.num_cameras}"
            )
        return self.cameras[int(number) - 1]

    @functools.cached_property
    def points_by_axis(self) -> np.ndarray:
        """The points as ``(3, N)`` float32 rows x, y, z (the renderer's vectorisable layout)."""
        return _frozen(self.points.T)

    @functools.cached_property
    def packed_colors(self) -> np.ndarray:
        """The colors as ``(N,)`` uint32 ``r | g << 8 | b << 16`` (the renderer's layout: one
        load per pixel)."""
        return _frozen(pack_rgb(self.colors))

    @functools.cached_property
    def stats_sample(self) -> np.ndarray:
        """A deterministic, evenly strided subset of at most 200,000 points, ``(M, 3)`` float32."""
        # Strided, not random: deterministic, and a cloud written view after view is sampled
        # from every view. -(-a // b) is the ceiling of a / b.
        stride = max(1, -(-self.num_points // _STATS_SAMPLE))
        return self.points[::stride]

    @functools.cached_property
    def fit_sample(self) -> np.ndarray:
        """A smaller strided subset (at most ~5,000 points) for per-view fitting, ``(M, 3)``
        float64 (the values of the float32 points, exactly)."""
        # A contiguous float64 copy: every view projects it in float64, and converting a strided
        # float32 view each time cost more than the projection.
        sample = self.stats_sample[:: max(1, -(-len(self.stats_sample) // _FIT_SAMPLE))]
        return _frozen(sample.astype(np.float64))

    @functools.cached_property
    def center(self) -> np.ndarray:
        """Robust center of the cloud: the per-axis median, ``(3,)`` float64.

        The median, not the mean, so that a few far outliers (sky, reflections) do not drag the
        orbit center of global views away from the scene.
        """
        return median(self.stats_sample.astype(np.float64))

    @functools.cached_property
    def centroid(self) -> np.ndarray:
        """The mean of all points, ``(3,)`` float64: the ``c`` of paper Eq. 3, taken literally."""
        return self.points.astype(np.float64).mean(axis=0)

    @functools.cached_property
    def radius(self) -> float:
        """Robust size: the 90th percentile of the distances to :attr:`center` (> 0)."""
        distances = np.linalg.norm(self.stats_sample - self.center, axis=1)
        return max(quantile(distances, 0.9), 1e-6)

    @functools.cached_property
    def point_spacing(self) -> float:
        """Typical distance between neighbouring points, in world units (> 0).

        Estimated from the input cameras: the median footprint of one pixel (``z / f``) at the
        depth of the points, which is the spacing of a cloud back-projected from those images.
        """
        footprints = []
        for camera in self.cameras:
            depth = camera.world_to_camera(self.fit_sample)[:, 2]
            depth = depth[depth > 0]
            if depth.size:
                footprints.append(median(depth) / max(camera.K[0, 0], camera.K[1, 1]))
        spacing = float(median(np.asarray(footprints))) if footprints else 0.0
        # Every point behind every camera (a hand-made scene): fall back to a scale-relative
        # size so "auto" splats still have a size.
        return spacing if spacing > 0 else self.radius * 1e-3

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the scene as an uncompressed ``.npz`` atomically; returns the path."""
        arrays = {
            "points": self.points,
            "colors": self.colors,
            "K": np.stack([camera.K for camera in self.cameras]),
            "c2w": np.stack([camera.c2w for camera in self.cameras]),
            "image_size": np.asarray(
                [[camera.width, camera.height] for camera in self.cameras], dtype=np.int32
            ),
            "source": np.asarray(json.dumps(self.source, sort_keys=True)),
        }
        if self.conf is not None:
            arrays["conf"] = self.conf
        return write_scene_arrays(path, arrays)

    def export_ply(self, path: str | os.PathLike[str]) -> Path:
        """Write the points and colors as a binary little-endian PLY (Open3D, MeshLab)."""
        return write_ply(path, self.points, self.colors)

    def export_cameras_json(self, path: str | os.PathLike[str]) -> Path:
        """Write the cameras (1-based numbers, K, camera-to-world, center) as JSON."""
        cameras = [camera.to_json(k) for k, camera in enumerate(self.cameras, start=1)]
        return write_cameras_json(path, cameras)


def load_scene(path: str | os.PathLike[str], *, max_points: int = MAX_SCENE_POINTS) -> Scene:
    """Read and validate a scene ``.npz`` written by :meth:`Scene.save`.

    Args:
        path: the file.
        max_points: refuse scenes with more points (checked from the array headers, before
            anything is decompressed): a 400 KB file can hold 25M points of one color.

    Raises:
        SceneFileError: the file is missing or unreadable, too large, a field is absent, has
            the wrong shape or type, or holds NaN/inf; the message names the file and field.
    """
    path = Path(path)
    data = read_scene_arrays(path, max_points=max_points)
    try:
        dims: dict[str, int] = {}
        intrinsics = check_array("K", data["K"], ("T", 3, 3), dims=dims, error=SceneFileError)
        c2w = check_array("c2w", data["c2w"], ("T", 4, 4), dims=dims, error=SceneFileError)
        sizes = check_array(
            "image_size", data["image_size"], ("T", 2), dims=dims, error=SceneFileError
        )
        cameras = tuple(
            Camera.from_c2w(intrinsics[k], c2w[k], int(sizes[k, 0]), int(sizes[k, 1]))
            for k in range(dims["T"])
        )
        source, problem = parse_json(str(data["source"])) if "source" in data else ({}, None)
        if problem is not None or not isinstance(source, dict):
            raise SceneFileError(f"source: not a JSON object of metadata ({problem})")
        return Scene(
            points=check_array("points", data["points"], ("N", 3), error=SceneFileError),
            colors=data["colors"],
            cameras=cameras,
            conf=data.get("conf"),
            source=source,
        )
    except SceneFileError as exc:
        raise SceneFileError(f"{path}: {exc}") from exc
    except (InvalidInputError, ValueError, TypeError, IndexError, OverflowError) as exc:
        raise SceneFileError(f"{path}: {exc}") from exc


def scene_from_rgbd(
    images: Sequence[np.ndarray],
    depths: Sequence[np.ndarray],
    cameras: Sequence[Camera],
    *,
    stride: int = 1,
    source: Mapping[str, Any] | None = None,
) -> Scene:
    """Back-project RGB-D images with known cameras into one colored point cloud.

    This is how tests build exact scenes and how users bring ScanNet-like data.

    Args:
        images: one RGB image per camera, ``(H, W, 3)`` uint8 (never BGR).
        depths: one z-depth map per camera in world units, ``(H, W)`` float; pixels with a
            non-finite or non-positive depth are skipped.
        cameras: the cameras, whose ``width`` x ``height`` must match their image.
        stride: keep every ``stride``-th pixel in both directions.
        source: metadata stored in the scene.

    Returns:
        A :class:`Scene` with the cameras in the given order.

    Convention:
        Pixel ``(u, v)`` (integers, pixel centers) with depth ``z`` lands at
        ``R @ (z * K⁻¹ [u, v, 1]) + t``.
    """
    if not (len(images) == len(depths) == len(cameras)) or not cameras:
        raise InvalidInputError(
            f"images/depths/cameras: need one of each per view, got "
            f"{len(images)}/{len(depths)}/{len(cameras)}"
        )
    if stride < 1:
        raise InvalidInputError(f"stride: must be ≥ 1, got {stride}")
    all_points: list[np.ndarray] = []
    all_colors: list[np.ndarray] = []
    for k, (image, depth, camera) in enumerate(zip(images, depths, cameras, strict=True)):
        size = (camera.height, camera.width)
        image = check_array(f"images[{k}]", image, (*size, 3))
        if image.dtype != np.uint8:
            raise InvalidInputError(f"images[{k}]: expected uint8 RGB, got {image.dtype}")
        depth = check_array(f"depths[{k}]", depth, size, finite=False).astype(np.float64)
        v, u = np.mgrid[0 : camera.height : stride, 0 : camera.width : stride]
        z = depth[v, u]
        valid = np.isfinite(z) & (z > 0)
        rays = np.stack([u[valid], v[valid], np.ones(int(valid.sum()))], axis=1)
        points_cam = (rays @ np.linalg.inv(camera.K).T) * z[valid][:, None]
        all_points.append(points_cam @ camera.R.T + camera.t)
        all_colors.append(image[v[valid], u[valid]])
    return Scene(
        points=np.concatenate(all_points).astype(np.float32),
        colors=np.concatenate(all_colors),
        cameras=tuple(cameras),
        source=dict(source or {"backend": "rgbd"}),
    )
