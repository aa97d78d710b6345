"""Shared fixtures. Thread counts are pinned before numpy loads: see think3d.threads."""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import tempfile  # noqa: E402

# No test writes into the user's reconstruction cache: the session's default cache is a temp
# folder (tests that need their own set THINK3D_CACHE_DIR themselves; subprocesses inherit).
os.environ.setdefault("THINK3D_CACHE_DIR", tempfile.mkdtemp(prefix="think3d-test-cache-"))

import shutil  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from think3d.geometry import look_at  # noqa: E402
from think3d.scene import Camera, Scene  # noqa: E402
from think3d.synthetic import Box, pinhole, scene_from_boxes  # noqa: E402

# Real data shipped beside the project (see ../shared/data/README.md for sources and licences).
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

FLOOR = (120, 100, 80)
AHEAD = (240, 240, 240)
RED = (220, 20, 20)
RED_TOP = (250, 140, 0)
BLUE = (20, 40, 220)
GREEN = (20, 200, 40)
WALL = (150, 150, 170)
AHEAD_RIGHT = (0, 230, 230)
AHEAD_LEFT = (230, 0, 230)


def sense_boxes() -> list[Box]:
    """Camera 1 at the origin looks along +z (y down): red to its right, blue to its left,
    green above, a white box ahead (its right face cyan, its left face magenta), a floor
    below, a wall far ahead. The red box's top face is orange. Most of the scene lies ahead,
    so camera 1 stands well off its center."""
    return [
        Box((-6, 1.0, -3), (6, 1.2, 9), color=FLOOR),
        Box((-6, -4.0, 8), (6, 1.0, 9), color=WALL),
        Box((1.2, -0.3, -0.5), (2.0, 1.0, 0.5), color=RED, face_colors={"-y": RED_TOP}),
        Box((-2.0, -0.3, -0.5), (-1.2, 1.0, 0.5), color=BLUE),
        Box((-0.5, -2.4, -0.5), (0.5, -1.6, 0.5), color=GREEN),
        Box(
            (-0.6, -0.8, 2.5),
            (0.6, 1.0, 3.5),
            color=AHEAD,
            face_colors={"+x": AHEAD_RIGHT, "-x": AHEAD_LEFT},
        ),
    ]


def sense_cameras(size: int = 96) -> list[Camera]:
    """Camera 1 looks ahead; a cube rig around it and an overhead camera capture the rest."""
    K = pinhole(size, size, fov_deg=90.0)
    wide = pinhole(size, size, fov_deg=120.0)
    origin = np.zeros(3)
    rig = [
        (origin, (0, 0, 1), (0, 1, 0)),  # 1: ahead (+z)
        (origin, (1, 0, 0), (0, 1, 0)),  # 2: right (+x)
        (origin, (-1, 0, 0), (0, 1, 0)),  # 3: left
        (origin, (0, -1, 0), (0, 0, 1)),  # 4: up (−y)
        (np.array([0.0, -3.0, 3.0]), (0, 4.0, 0), (0, 0, -1)),  # 5: overhead, looking down
        (np.array([3.0, -0.5, 3.0]), (-1, 0.1, 0), (0, 1, 0)),  # 6: the white box's right side
        (np.array([-3.0, -0.5, 3.0]), (1, 0.1, 0), (0, 1, 0)),  # 7: and its left side
    ]
    cameras = []
    for number, (eye, direction, down) in enumerate(rig, start=1):
        R = look_at(eye, eye + np.asarray(direction, dtype=float), world_down=down)
        intrinsics = wide if number >= 5 else K
        cameras.append(Camera(K=intrinsics, R=R, t=eye, width=size, height=size))
    return cameras


@pytest.fixture(scope="session")
def sense_scene() -> Scene:
    return scene_from_boxes(sense_boxes(), sense_cameras(), name="senses")


def shades(rgb: tuple[int, int, int]) -> np.ndarray:
    """Every color a face of ``rgb`` can take in think3d.synthetic (per-face shading)."""
    from think3d.synthetic import _SHADE

    return np.unique(
        np.clip(
            np.round(np.asarray(rgb) * np.array(sorted(set(_SHADE.values())))[:, None]), 0, 255
        ).astype(np.uint8),
        axis=0,
    )


def color_mask(image: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    """``(H, W)`` bool: pixels showing a face of color ``rgb``."""
    candidates = shades(rgb)
    return (image[:, :, None, :] == candidates[None, None]).all(axis=-1).any(axis=-1)


@pytest.fixture
def shared_copy(tmp_path: Path):
    """Copy a file or folder of ../shared/data into a temp dir (CI mounts it read-only)."""

    def copy(relative: str) -> Path:
        source = SHARED_DATA / relative
        if not source.exists():
            pytest.skip(f"shared data {relative} is not present")
        target = tmp_path / "shared" / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        if source.is_dir():
            shutil.copytree(source, target)
        else:
            shutil.copy2(source, target)
        return target

    return copy
