"""The classical COLMAP backend: a pose oracle on textured synthetic scenes, a clear failure on
real few-view inputs."""

from __future__ import annotations

import numpy as np
import pytest

from think3d.errors import ReconstructionError
from think3d.geometry import look_at
from think3d.recon import BackendOptions, create_backend, reconstruct
from think3d.recon.postprocess import reanchor
from think3d.scene import Camera
from think3d.synthetic import Box, pinhole, raycast

pytest.importorskip("pycolmap")

COLMAP = create_backend(BackendOptions("colmap"))


def textured_views(count: int = 5):
    boxes = [
        Box((-3, 1.0, -3), (3, 1.2, 6), color=(200, 180, 150), noise=0.25),
        Box((-3, -2, 5), (3, 1.0, 5.5), color=(180, 200, 220), noise=0.25),
        Box((-0.8, 0.2, 2.0), (0.0, 1.0, 2.8), color=(230, 90, 80), noise=0.15),
        Box((0.5, -0.2, 2.8), (1.3, 1.0, 3.6), color=(90, 200, 120), noise=0.15),
    ]
    cameras = []
    for x in np.linspace(-1.2, 1.2, count):
        eye = np.array([x, -0.3 - 0.1 * x, -0.5])
        cameras.append(
            Camera(
                K=pinhole(320, 240, 70),
                R=look_at(eye, np.array([0.0, 0.5, 3.0])),
                t=eye,
                width=320,
                height=240,
            )
        )
    return [raycast(boxes, camera)[0] for camera in cameras], cameras


def test_recovers_known_poses_up_to_scale():
    images, truth = textured_views()
    scene = reconstruct(images, COLMAP, cache=False).scene
    assert scene.num_cameras == len(truth) and scene.num_points > 100
    true_poses, _ = reanchor(np.stack([c.c2w for c in truth]), np.zeros((1, 3)))
    estimated = np.stack([c.c2w for c in scene.cameras])
    np.testing.assert_allclose(estimated[0], np.eye(4), atol=1e-9)  # re-anchored
    # Both are anchored at camera 1: what is left is COLMAP's arbitrary scale.
    centers, true_centers = estimated[:, :3, 3], true_poses[:, :3, 3]
    scale = (centers * true_centers).sum() / (centers * centers).sum()
    error = np.linalg.norm(scale * centers - true_centers, axis=1).max()
    assert error < 0.02 * np.linalg.norm(true_centers, axis=1).max()
    for R, R_true in zip(estimated[:, :3, :3], true_poses[:, :3, :3], strict=True):
        angle = np.degrees(np.arccos(np.clip((np.trace(R.T @ R_true) - 1) / 2, -1, 1)))
        assert angle < 1.0
    focal = scene.camera(1).K[0, 0]
    assert focal == pytest.approx(truth[0].K[0, 0], rel=0.03)  # one shared focal length
    assert scene.camera(1).K[0, 2] == pytest.approx(159.5)  # COLMAP's +0.5 convention undone
    assert scene.source["backend"] == "colmap"


def test_real_few_view_images_fail_cleanly_naming_pi3(shared_copy):
    folder = shared_copy("house")
    with pytest.raises(ReconstructionError, match="pi3"):
        reconstruct(sorted(folder.glob("image_*.png")), COLMAP, cache=False)


def test_one_image_is_a_clear_error():
    images, _ = textured_views(2)
    with pytest.raises(ReconstructionError, match="at least 2"):
        reconstruct(images[:1], COLMAP, cache=False)
