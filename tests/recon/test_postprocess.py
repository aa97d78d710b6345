"""Intrinsics recovery, re-anchoring, filtering and capping on synthetic predictions."""

from __future__ import annotations

import numpy as np
import pytest

from think3d.errors import ReconstructionError
from think3d.geometry import look_at
from think3d.recon.postprocess import (
    depth_edges,
    points_to_scene,
    reanchor,
    recover_intrinsics,
    rescale_intrinsics,
    select_points,
)


def rays_of(K: np.ndarray, width: int, height: int) -> np.ndarray:
    v, u = np.mgrid[0:height, 0:width]
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    return np.stack([x, y], axis=-1)[None]


def test_intrinsics_recovery_is_exact_on_rays_of_a_known_camera():
    K = np.array([[250.0, 0, 41.5], [0, 230.0, 27.5], [0, 0, 1]])  # centered: (83-1)/2, (56-1)/2
    recovered = recover_intrinsics(rays_of(K, 84, 56))
    np.testing.assert_allclose(recovered[0], K, rtol=1e-12)


def test_intrinsics_rescale_to_the_original_image():
    K = recover_intrinsics(
        rays_of(np.array([[300.0, 0, 286.5], [0, 300, 216.5], [0, 0, 1]]), 574, 434)
    )[0]
    original = rescale_intrinsics(K, (574, 434), (640, 480))
    assert original[0, 0] == pytest.approx(300 * 640 / 574)
    assert original[1, 1] == pytest.approx(300 * 480 / 434)
    # A centered principal point stays centered in the original image.
    assert (original[0, 2], original[1, 2]) == pytest.approx((319.5, 239.5))


def test_reanchor_makes_camera_one_the_identity():
    rng = np.random.default_rng(0)
    c2w = np.tile(np.eye(4), (3, 1, 1))
    for k in range(3):
        eye = rng.normal(size=3)
        c2w[k, :3, :3] = look_at(eye, eye + rng.normal(size=3))
        c2w[k, :3, 3] = eye
    points = rng.normal(size=(50, 3))
    poses, moved = reanchor(c2w, points)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-12)
    # Relative geometry is unchanged: points seen from camera 2 have the same coordinates.
    in_cam2_before = (points - c2w[1, :3, 3]) @ c2w[1, :3, :3]
    in_cam2_after = (moved - poses[1, :3, 3]) @ poses[1, :3, :3]
    np.testing.assert_allclose(in_cam2_after, in_cam2_before, atol=1e-10)


def test_selection_keeps_confident_pixels_and_drops_depth_edges():
    confidence = np.full((1, 6, 8), 0.9)
    confidence[0, 0, :] = 0.05  # below the threshold
    depth = np.ones((1, 6, 8))
    depth[0, :, 5:] = 3.0  # a depth step between columns 4 and 5
    kept = select_points(confidence, depth, threshold=0.1, edge_rtol=0.03, max_points=10**6)
    rows, cols = np.unravel_index(kept, (6, 8))
    assert 0 not in rows
    assert not np.isin(cols, [4, 5]).any()  # both sides of the step
    assert len(kept) == 5 * 6
    assert depth_edges(depth, 0.03)[0, 2].tolist() == [False] * 4 + [True, True] + [False] * 2
    everything = select_points(confidence, depth, threshold=0.1, edge_rtol=None, max_points=10**6)
    assert len(everything) == 5 * 8


def test_cap_is_deterministic_and_even():
    confidence = np.full((2, 30, 40), 0.5)
    depth = np.ones((2, 30, 40))
    first = select_points(confidence, depth, threshold=0.1, edge_rtol=None, max_points=100)
    second = select_points(confidence, depth, threshold=0.1, edge_rtol=None, max_points=100)
    np.testing.assert_array_equal(first, second)
    assert len(first) == 100 and first[0] == 0 and first[-1] == 2 * 30 * 40 - 1
    assert np.ptp(np.diff(first)) <= 1  # evenly spaced


def test_scene_assembly_and_empty_result():
    height, width = 28, 42
    K = np.array([[40.0, 0, (width - 1) / 2], [0, 40.0, (height - 1) / 2], [0, 0, 1]])
    rays = rays_of(K, width, height)[0]
    local = np.concatenate([rays * 2.0, np.full((height, width, 1), 2.0)], axis=-1)
    c2w = np.tile(np.eye(4), (2, 1, 1))
    c2w[:, :3, 3] = [[1, 2, 3], [1.5, 2, 3]]
    world = local[None] + c2w[:, None, None, :3, 3]
    images = np.random.default_rng(0).integers(0, 255, size=(2, height, width, 3), dtype=np.uint8)
    scene = points_to_scene(
        points_world=world,
        local_points=np.stack([local, local]),
        c2w=c2w,
        images=images,
        confidence=np.full((2, height, width), 0.9),
        original_sizes=[(84, 56), (42, 28)],
        threshold=0.1,
        edge_rtol=0.03,
        max_points=10**6,
        source={"backend": "test"},
    )
    np.testing.assert_allclose(scene.camera(1).c2w, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(scene.camera(2).t, [0.5, 0, 0], atol=1e-12)
    assert (scene.camera(1).width, scene.camera(1).height) == (84, 56)
    assert scene.camera(1).K[0, 0] == pytest.approx(80.0)  # K at the stated image size
    assert scene.camera(2).K[0, 0] == pytest.approx(40.0)
    np.testing.assert_array_equal(scene.colors, images.reshape(-1, 3))
    np.testing.assert_allclose(
        scene.points[: width * height], (local - 0).reshape(-1, 3), atol=1e-5
    )
    with pytest.raises(ReconstructionError, match="confidence"):
        points_to_scene(
            points_world=world,
            local_points=np.stack([local, local]),
            c2w=c2w,
            images=images,
            confidence=np.zeros((2, height, width)),
            original_sizes=[(84, 56)] * 2,
            threshold=0.1,
            edge_rtol=0.03,
            max_points=10,
            source={},
        )
