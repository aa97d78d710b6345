"""View geometry against analytic expectations."""

from __future__ import annotations

import numpy as np
import pytest

from think3d import RenderOptions, ViewOptions, render_points, render_view
from think3d.errors import InvalidInputError
from think3d.geometry import (
    delta_rotation,
    ego_camera,
    global_camera,
    global_scene_rotation,
    look_at,
    make_view,
    validate_angles,
)
from think3d.scene import Camera
from think3d.synthetic import pinhole

ANGLES = [(0, 0), (30, 0), (0, 30), (-120, 45), (180, -90), (75.5, -12.25)]


def test_delta_rotation_at_zero_is_identity():
    np.testing.assert_array_equal(delta_rotation(0, 0), np.eye(3))


@pytest.mark.parametrize(("azimuth", "elevation"), ANGLES)
def test_delta_rotation_is_a_proper_rotation(azimuth, elevation):
    rotation = delta_rotation(azimuth, elevation)
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0)


@pytest.mark.parametrize(("azimuth", "elevation"), ANGLES)
def test_delta_rotation_forward_is_the_spherical_direction(azimuth, elevation):
    a, b = np.radians(azimuth), np.radians(elevation)
    expected = [np.cos(b) * np.sin(a), -np.sin(b), np.cos(b) * np.cos(a)]
    np.testing.assert_allclose(delta_rotation(azimuth, elevation)[:, 2], expected, atol=1e-12)


def test_delta_rotation_senses_in_camera_coordinates():
    # +90° azimuth: forward becomes right (+x), not left; +90° elevation: forward becomes up
    # (−y, since y points down), not down.
    np.testing.assert_allclose(delta_rotation(90, 0) @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(delta_rotation(0, 90) @ [0, 0, 1], [0, -1, 0], atol=1e-12)
    # Elevation keeps the horizon level: the right axis stays horizontal.
    assert abs((delta_rotation(40, 25) @ [1, 0, 0])[1]) < 1e-12


def anchor(width=64, height=48) -> Camera:
    R = look_at(np.array([1.0, -0.5, -2.0]), np.array([0.0, 0.5, 1.0]))
    return Camera(
        K=pinhole(width, height, 60), R=R, t=np.array([1.0, -0.5, -2.0]), width=width, height=height
    )


def test_ego_camera_turns_in_place():
    cam = anchor()
    turned = ego_camera(cam, 30, 10, (64, 48), fov_deg=None)
    np.testing.assert_array_equal(turned.t, cam.t)
    np.testing.assert_allclose(turned.R, cam.R @ delta_rotation(30, 10), atol=1e-12)
    # Paper Eq. 4 form: ΔR_world R_i with ΔR_world = R_i ΔR R_iᵀ.
    world = cam.R @ delta_rotation(30, 10) @ cam.R.T
    np.testing.assert_allclose(turned.R, world @ cam.R, atol=1e-12)


def test_ego_camera_field_of_view():
    turned = ego_camera(anchor(), 0, 0, (200, 100), fov_deg=110)
    half = np.degrees(np.arctan((turned.width / 2) / turned.K[0, 0]))
    assert half == pytest.approx(55.0)
    assert turned.K[0, 0] == turned.K[1, 1]
    assert (turned.K[0, 2], turned.K[1, 2]) == (99.5, 49.5)


@pytest.mark.parametrize(("azimuth", "elevation"), ANGLES)
def test_global_orbit_keeps_the_distance_and_the_view_of_the_center(azimuth, elevation):
    cam = anchor()
    center = np.array([0.2, 0.4, 1.5])
    view = global_camera(cam, center, azimuth, elevation, (64, 48))
    assert view.near is None
    assert np.linalg.norm(view.camera.t - center) == pytest.approx(np.linalg.norm(cam.t - center))
    # The center keeps its coordinates in the camera frame: the orbit is rigid about it.
    np.testing.assert_allclose(
        view.camera.world_to_camera(center[None]), cam.world_to_camera(center[None]), atol=1e-9
    )


def test_global_positive_azimuth_moves_the_camera_right_and_elevation_up():
    cam = Camera(K=pinhole(64, 48), R=np.eye(3), t=np.zeros(3), width=64, height=48)
    center = np.array([0.0, 0.0, 4.0])
    right = global_camera(cam, center, 90, 0, (64, 48)).camera
    np.testing.assert_allclose(right.t, [4, 0, 4], atol=1e-12)  # to camera 1's right (+x)
    np.testing.assert_allclose(right.forward, [-1, 0, 0], atol=1e-12)  # looking back at c
    top = global_camera(cam, center, 0, 90, (64, 48)).camera
    np.testing.assert_allclose(top.t, [0, -4, 4], atol=1e-12)  # above (−y)
    np.testing.assert_allclose(top.forward, [0, 1, 0], atol=1e-12)  # looking down
    np.testing.assert_allclose(top.right, [1, 0, 0], atol=1e-12)  # left/right preserved


def test_global_view_equals_paper_eq3_scene_rotation():
    """Rendering x' = s ΔR (x − c) + c with the anchor equals rendering x with the orbit."""
    rng = np.random.default_rng(3)
    points = rng.normal([0, 0.5, 1.5], 0.8, size=(4000, 3)).astype(np.float64)
    colors = rng.integers(0, 256, size=(4000, 3), dtype=np.uint8)
    cam = anchor(80, 60)
    center = np.median(points, axis=0)
    for azimuth, elevation, zoom in [(35, 20, 1.0), (-60, -10, 1.5), (120, 70, 0.8)]:
        rotation = global_scene_rotation(cam, azimuth, elevation)
        moved = zoom * (points - center) @ rotation.T + center
        literal = render_points(
            moved.astype(np.float32), colors, cam, render_options=RenderOptions(splat=1)
        )
        view = global_camera(cam, center, azimuth, elevation, (80, 60), zoom=zoom)
        orbit = render_points(
            points.astype(np.float32), colors, view.camera, render_options=RenderOptions(splat=1)
        )
        # Same image up to float rounding at pixel borders.
        assert (literal.index == orbit.index).mean() > 0.995


def test_back_off_fits_the_requested_fraction_and_only_moves_back():
    rng = np.random.default_rng(0)
    # A room around the camera: the orbit position lies inside the cloud.
    points = rng.uniform([-4, -2, -4], [4, 1, 6], size=(20000, 3))
    cam = Camera(K=pinhole(64, 48, 60), R=np.eye(3), t=np.zeros(3), width=64, height=48)
    center = np.median(points, axis=0)
    plain = global_camera(cam, center, 30, 20, (64, 48)).camera
    fitted = global_camera(cam, center, 30, 20, (64, 48), fit_points=points, fit_fraction=0.9)
    offset = fitted.camera.t - plain.t
    distance = float(np.linalg.norm(offset))
    assert distance > 0
    np.testing.assert_allclose(offset / distance, -plain.forward, atol=1e-9)
    assert fitted.near == pytest.approx(distance)  # the cutaway plane is the orbit position
    uv, depth = fitted.camera.project(points)
    inside = (
        (depth > 0)
        & (uv[:, 0] >= -0.5)
        & (uv[:, 0] < 63.5)
        & (uv[:, 1] >= -0.5)
        & (uv[:, 1] < 47.5)
    )
    assert inside.mean() >= 0.9 - 1e-3
    # A scene already in view needs no back-off.
    far_cam = Camera(
        K=pinhole(64, 48, 60), R=np.eye(3), t=np.array([0, 0, -40.0]), width=64, height=48
    )
    assert global_camera(far_cam, center, 0, 0, (64, 48), fit_points=points).near is None


def test_zoom_scales_the_distance_to_the_center():
    cam = anchor()
    center = np.array([0.0, 0.5, 1.0])
    near = global_camera(cam, center, 10, 10, (64, 48), zoom=2.0).camera
    base = global_camera(cam, center, 10, 10, (64, 48)).camera
    np.testing.assert_allclose(near.t - center, (base.t - center) / 2, atol=1e-12)


def test_zoom_in_makes_objects_larger(sense_scene):
    literal = ViewOptions(back_off=False)
    wide = render_view(sense_scene, 1, "global", 0, 0, 128, view_options=literal, glyphs=False)
    close = render_view(
        sense_scene,
        1,
        "global",
        0,
        0,
        128,
        view_options=ViewOptions(back_off=False, zoom=1.5),
        glyphs=False,
    )
    from .conftest import AHEAD, color_mask

    assert color_mask(close.image, AHEAD).sum() > 1.5 * color_mask(wide.image, AHEAD).sum()


@pytest.mark.parametrize(
    ("azimuth", "elevation", "message"),
    [
        (181, 0, "azimuth"),
        (-180.5, 0, "azimuth"),
        (0, 91, "elevation"),
        (0, -90.01, "elevation"),
        (float("nan"), 0, "azimuth"),
        (0, float("inf"), "elevation"),
        ("45", 0, "azimuth"),
        (True, 0, "azimuth"),
    ],
)
def test_angles_out_of_range_are_rejected_not_clamped(azimuth, elevation, message):
    with pytest.raises(InvalidInputError, match=message):
        validate_angles(azimuth, elevation)


def test_angle_range_bounds_are_inclusive():
    assert validate_angles(-180, 90) == (-180.0, 90.0)
    assert validate_angles(180, -90) == (180.0, -90.0)


def test_make_view_validates_camera_and_mode(sense_scene):
    with pytest.raises(InvalidInputError, match=r"cameras 1\.\.7"):
        make_view(sense_scene, 0, "ego", 0, 0)
    with pytest.raises(InvalidInputError, match="out of range"):
        make_view(sense_scene, 8, "ego", 0, 0)
    with pytest.raises(InvalidInputError, match="mode"):
        make_view(sense_scene, 1, "orbit", 0, 0)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="zoom"):
        ViewOptions(zoom=0)


def test_output_size_follows_the_anchor_aspect(sense_scene):
    view = make_view(sense_scene, 1, "global", 0, 0, 100)
    assert (view.camera.width, view.camera.height) == (100, 100)


def test_resized_keeps_the_field_of_view_without_stretching():
    cam = anchor(64, 48)
    same = cam.resized(128, 96)
    assert same.K[0, 0] == pytest.approx(2 * cam.K[0, 0])
    assert same.K[0, 2] == pytest.approx(63.5)
    wider = cam.resized(128, 48)  # extra width: margins, focal from the height
    assert wider.K[0, 0] == pytest.approx(cam.K[0, 0]) == wider.K[1, 1] / cam.K[1, 1] * cam.K[0, 0]
    assert wider.K[0, 2] == pytest.approx(cam.K[0, 2] + 32)


def test_look_at_builds_an_opencv_rotation():
    R = look_at(np.zeros(3), np.array([0.0, 0.0, 5.0]))
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    R = look_at(np.zeros(3), np.array([3.0, 0.0, 0.0]))
    np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], [0, 1, 0], atol=1e-12)  # image down stays world down
    with pytest.raises(InvalidInputError):
        look_at(np.zeros(3), np.array([0.0, 2.0, 0.0]))


def _elongated_scene():
    """A floor 12 m along world x and 3 m along z, cameras looking roughly along +z, y down."""
    from think3d.scene import Scene

    K = pinhole(64, 48, fov_deg=70.0)
    tilt = np.deg2rad(10.0)  # the cameras look 10° to the right of +z: the frame is not theirs
    forward = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    cameras = [
        Camera(
            K=K,
            R=look_at(np.array([x, -1.0, -1.0]), np.array([x, -1.0, -1.0]) + forward),
            t=np.array([x, -1.0, -1.0]),
            width=64,
            height=48,
        )
        for x in (-2.0, 2.0)
    ]
    x, z = np.meshgrid(np.linspace(-6, 6, 121), np.linspace(0, 3, 31))
    x, z = x.ravel(), z.ravel()
    points = np.stack([x, np.zeros_like(x), z], axis=1)
    points[:, 1] += 0.5 * (x > 4)  # a step on one side: the mean is not the median
    colors = np.full((len(points), 3), 128, dtype=np.uint8)
    return Scene(points=points.astype(np.float32), colors=colors, cameras=cameras)


def test_scene_anchor_is_a_frame_of_the_scene_not_of_a_camera():
    from think3d.geometry import scene_anchor

    scene = _elongated_scene()
    anchor = scene_anchor(scene)
    R = anchor.R
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # Up (−y of the camera) is the cameras' mean up, world −y here.
    np.testing.assert_allclose(-R[:, 1], [0.0, -1.0, 0.0], atol=1e-9)
    # It looks along the cloud's shorter horizontal axis (world z), not the cameras' 10° yaw.
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, 1.0], atol=1e-6)
    for camera in scene.cameras:
        assert np.abs(camera.R - R).max() > 0.1
    np.testing.assert_allclose(anchor.t, scene.center - scene.radius * R[:, 2], atol=1e-9)


def test_paper_views_orbit_the_centroid_without_back_off():
    from think3d.geometry import ViewOptions, make_view

    scene = _elongated_scene()
    paper = ViewOptions.paper()
    with pytest.warns(DeprecationWarning, match="ViewOptions.paper"):
        assert paper.is_paper and not ViewOptions().is_paper
    assert paper == ViewOptions.preset("paper") and ViewOptions() == ViewOptions.preset("ours")
    np.testing.assert_allclose(scene.centroid, scene.points.astype(np.float64).mean(axis=0))
    assert np.abs(scene.centroid - scene.center).max() > 1e-3  # mean and median differ here
    for mode in ("global", "ego"):
        view = make_view(scene, 1, mode, 0.0, 0.0, 64, view_options=paper)
        np.testing.assert_allclose(view.camera.R, scene.camera(1).R, atol=1e-12)
        np.testing.assert_allclose(view.camera.t, scene.camera(1).t, atol=1e-12)
        np.testing.assert_allclose(view.camera.K, scene.camera(1).K, atol=1e-9)
        assert view.near is None  # no cutaway
    # A half orbit about the vertical axis through the centroid mirrors the camera's
    # horizontal position through the centroid and keeps its height.
    half = make_view(scene, 1, "global", 180.0, 0.0, 64, view_options=paper)
    t, c = scene.camera(1).t, scene.centroid
    np.testing.assert_allclose(half.camera.t, [2 * c[0] - t[0], t[1], 2 * c[2] - t[2]], atol=1e-9)
