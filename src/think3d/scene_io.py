"""Scene files: the ``.npz`` format (written atomically, read back with its size checked from
the array headers before anything is decompressed), PLY and camera JSON exports. Plain arrays
in and out; :mod:`think3d.scene` turns them into a :class:`~think3d.scene.Scene`.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from think3d._io import atomic_open, atomic_write_bytes, atomic_write_json
from think3d.errors import SceneFileError
from think3d.limits import MAX_SCENE_BYTES, MAX_SCENE_CAMERAS, MAX_SCENE_POINTS, echo

__all__ = [
    "CAMERA_ARRAYS",
    "SCENE_FORMAT_VERSION",
    "read_scene_arrays",
    "write_cameras_json",
    "write_ply",
    "write_scene_arrays",
]

SCENE_FORMAT_VERSION = 1
REQUIRED_FIELDS = ("points", "colors", "K", "c2w", "image_size")


def write_scene_arrays(path: str | os.PathLike[str], arrays: Mapping[str, np.ndarray]) -> Path:
    """Write a scene's arrays (and its ``format_version``) as an uncompressed ``.npz``,
    atomically; returns the path."""
    path = Path(path)
    stored: dict[str, Any] = {  # Any: numpy's stubs reserve allow_pickle among **kwds
        "format_version": np.asarray(SCENE_FORMAT_VERSION, dtype=np.int32),
        **arrays,
    }
    # Uncompressed: the points and colors of a 1M-point scene load in 8 ms, against 37 ms
    # compressed (2.6x the bytes on disk); the cache reads scenes far more than it writes.
    with atomic_open(path) as handle:
        np.savez(handle, **stored)
    return path


def read_scene_arrays(
    path: str | os.PathLike[str], *, max_points: int = MAX_SCENE_POINTS
) -> dict[str, np.ndarray]:
    """A scene file's arrays, every required field present and its format version one this
    think3d reads.

    Raises:
        SceneFileError: the file is missing or unreadable, too large (checked from the array
            headers first: a 400 KB file can hold 25M points of one color), a field is absent
            or the version is newer; the message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise SceneFileError(f"{path}: no such scene file (make one with `think3d demo-scene`)")
    try:
        # Read once into memory: the size check and the load see the same bytes even if the
        # file is replaced in between (the cache's writers replace files atomically).
        raw = path.read_bytes()
        _check_scene_size(io.BytesIO(raw), max_points)
        data = dict(np.load(io.BytesIO(raw), allow_pickle=False))  # never unpickle a file
    except SceneFileError as exc:
        raise SceneFileError(f"{path}: {exc}") from None
    except Exception as exc:  # numpy and zipfile raise many types for a damaged file
        raise SceneFileError(f"{path}: not a readable scene .npz ({exc})") from None
    missing = [name for name in REQUIRED_FIELDS if name not in data]
    if missing:
        raise SceneFileError(f"{path}: missing field(s) {', '.join(missing)}")
    stored = np.asarray(data.get("format_version", SCENE_FORMAT_VERSION))
    if stored.shape != () or stored.dtype.kind not in "iu":
        raise SceneFileError(
            f"{path}: format_version must be one integer, got {echo(stored.tolist())}"
        )
    version = int(stored)
    if version > SCENE_FORMAT_VERSION:  # older versions read; a newer one may mean other fields
        raise SceneFileError(
            f"{path}: format_version {version} is newer than this think3d "
            f"({SCENE_FORMAT_VERSION}); upgrade think3d"
        )
    return data


def write_ply(path: str | os.PathLike[str], points: np.ndarray, colors: np.ndarray) -> Path:
    """Write points and colors as a binary little-endian PLY (Open3D, MeshLab)."""
    count = len(points)
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        "comment written by think3d\n"
        f"element vertex {count}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        "end_header\n"
    ).encode("ascii")
    vertex = np.empty(
        count,
        dtype=[
            ("x", "<f4"),
            ("y", "<f4"),
            ("z", "<f4"),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
        ],
    )
    for axis, name in enumerate("xyz"):
        vertex[name] = points[:, axis]
    for channel, name in enumerate(("red", "green", "blue")):
        vertex[name] = colors[:, channel]
    atomic_write_bytes(path, header + vertex.tobytes())
    return Path(path)


def write_cameras_json(path: str | os.PathLike[str], cameras: list[dict[str, Any]]) -> Path:
    """Write cameras (each ``Camera.to_json``'s object) as JSON, with their convention."""
    document = {
        "convention": "OpenCV camera frame (x right, y down, z forward); c2w maps camera "
        "to world; pixel centers at integer coordinates; cameras numbered from 1",
        "cameras": cameras,
    }
    atomic_write_json(path, document)
    return Path(path)


CAMERA_ARRAYS = dict.fromkeys(("K.npy", "c2w.npy", "image_size.npy"), MAX_SCENE_CAMERAS)
"""The per-camera arrays of a scene file and their limit on cameras."""


def _check_scene_size(source: io.BytesIO, max_points: int) -> None:
    """Refuse a scene whose arrays are too large, reading only the zip directory and each
    array's ``.npy`` header (a few bytes decompressed per array)."""
    import zipfile  # here, not at import (4 ms before a first frame)

    with zipfile.ZipFile(source) as bundle:
        members = bundle.infolist()
        declared = sum(member.file_size for member in members)
        if declared > MAX_SCENE_BYTES:
            raise SceneFileError(
                f"its arrays would take {declared / 1e9:.1f} GB (at most "
                f"{MAX_SCENE_BYTES / 1e9:.1f} GB, think3d.limits.MAX_SCENE_BYTES)"
            )
        for member in members:
            limit = CAMERA_ARRAYS.get(member.filename, max_points)
            if member.filename not in ("points.npy", "colors.npy", "conf.npy", *CAMERA_ARRAYS):
                continue
            with bundle.open(member) as handle:
                major, _ = np.lib.format.read_magic(handle)
                read_header = (
                    np.lib.format.read_array_header_1_0
                    if major == 1
                    else np.lib.format.read_array_header_2_0
                )
                shape, _, _ = read_header(handle)
            count = int(shape[0]) if shape else 0
            if member.filename in CAMERA_ARRAYS and count > limit:
                # A million cameras fit in a 1.6 MB file and take a minute to build.
                raise SceneFileError(
                    f"{member.filename[:-4]}: {count:,} cameras, more than the limit of "
                    f"{limit:,} (think3d.limits.MAX_SCENE_CAMERAS)"
                )
            if count > limit:
                raise SceneFileError(
                    f"{member.filename[:-4]}: {count:,} points, more than the limit of "
                    f"{max_points:,} (load_scene(..., max_points=N) to allow more)"
                )
