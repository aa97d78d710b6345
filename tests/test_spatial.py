"""The geometry of the spatial tools against analytic expectations on exact synthetic scenes:
camera poses with counter-literal signs, pointing into an input image, gravity on a tilted
scene."""

from __future__ import annotations

import numpy as np
import pytest

from think3d.errors import InvalidInputError
from think3d.geometry import gravity_up, heading_angle, look_at
from think3d.scene import Camera, Scene
from think3d.spatial import Place, camera_pose, locate
from think3d.synthetic import pinhole, scene_from_boxes

from .conftest import sense_boxes, sense_cameras


def _yawed(degrees: float) -> np.ndarray:
    """Camera-to-world rotation of a level camera (y down) turned ``degrees`` to the right."""
    a = np.radians(degrees)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _scene(cameras: list[Camera]) -> Scene:
    rng = np.random.default_rng(0)
    points = rng.normal(size=(200, 3)).astype(np.float32) + np.array([0, 0, 5], np.float32)
    colors = np.full((200, 3), 128, np.uint8)
    return Scene(points=points, colors=colors, cameras=tuple(cameras))


def _camera(t, R) -> Camera:
    return Camera(K=pinhole(64, 48, fov_deg=60.0), R=R, t=np.asarray(t, float), width=64, height=48)


def test_camera_pose_is_the_known_relative_pose_with_counter_literal_signs():
    # Camera 2 stands 1.3 to the right of camera 1 and 0.2 behind it, turned 40° to the LEFT:
    # the words must follow the geometry, not the order of the cameras.
    first = _camera([0, 0, 0], np.eye(3))
    second = _camera([1.3, 0, -0.2], _yawed(-40.0))
    scene = _scene([first, second])
    pose = camera_pose(scene, 2, relative_to=1)
    assert pose.position.right == pytest.approx(1.3, abs=1e-6)
    assert pose.position.forward == pytest.approx(-0.2, abs=1e-6)
    assert pose.position.up == pytest.approx(0.0, abs=1e-6)
    assert pose.distance == pytest.approx(np.hypot(1.3, 0.2), abs=1e-6)
    assert pose.yaw == pytest.approx(-40.0, abs=1e-6) and pose.pitch == pytest.approx(0, abs=1e-6)
    assert pose.sentence() == (
        "Camera 2 is 1.30 to the right of camera 1 and 0.20 behind it, turned 40° to the left "
        "(scene units)."
    )
    assert set(pose.to_json()) == {"camera", "relative_to", "position", "distance", "yaw",
                                   "pitch", "units"}  # fmt: skip
    # Swapped: camera 1 seen from camera 2 is turned 40° to the right.
    back = camera_pose(scene, 1, relative_to=2)
    assert back.yaw == pytest.approx(40.0, abs=1e-6)
    expected = second.R.T @ (first.t - second.t)
    assert (back.position.right, back.position.forward) == pytest.approx(
        (expected[0], expected[2]), abs=1e-6
    )


def test_pitch_is_the_difference_of_angles_above_the_horizon():
    level = _camera([0, 0, 0], np.eye(3))
    # Looking 30° up: forward (0, -sin 30°, cos 30°) in y-down coordinates.
    up30 = look_at(np.zeros(3), np.array([0.0, -np.sin(np.radians(30)), np.cos(np.radians(30))]))
    scene = _scene([level, _camera([0, 0, 1], up30), _camera([0, 0, 2], np.eye(3))])
    # Gravity is the mean of three up vectors, one tilted by 30°: compare against that.
    pose = camera_pose(scene, 2, relative_to=1)
    up = gravity_up(scene)
    expected = np.degrees(np.arcsin(scene.camera(2).forward @ up)) - np.degrees(
        np.arcsin(scene.camera(1).forward @ up)
    )
    assert pose.pitch == pytest.approx(expected, abs=1e-6) and pose.pitch > 25
    assert "more upward" in pose.sentence()


def test_gravity_is_the_mean_up_and_survives_a_tilted_scene():
    # The whole rig rolled 25° about the world z axis: gravity (and headings) roll with it.
    roll = np.radians(25)
    tilt = np.array([[np.cos(roll), -np.sin(roll), 0], [np.sin(roll), np.cos(roll), 0], [0, 0, 1]])
    cameras = [_camera(tilt @ np.array([x, 0, 0]), tilt @ _yawed(y)) for x, y in ((0, 0), (1, 30))]
    scene = _scene(cameras)
    assert gravity_up(scene) == pytest.approx(tilt @ np.array([0, -1.0, 0]), abs=1e-9)
    assert camera_pose(scene, 2, 1).yaw == pytest.approx(30.0, abs=1e-6)
    assert heading_angle(np.array([0, 0, 1.0]), np.array([0, -1.0, 0]), np.array([0, -1.0, 0])) == 0


@pytest.fixture(scope="module")
def boxes_scene() -> Scene:
    return scene_from_boxes(sense_boxes(), sense_cameras(96), name="senses")


def _grounded(camera: Camera, point: np.ndarray) -> tuple[float, float]:
    pixels, _ = camera.project(point[None])
    u, v = pixels[0]
    return (u + 0.5) / camera.width * 1000, (v + 0.5) / camera.height * 1000


def test_locate_at_a_known_object_returns_its_visible_surface(boxes_scene):
    # The white box ahead of camera 1 spans x -0.6..0.6, y -0.8..1.0, front face at z = 2.5.
    camera = boxes_scene.camera(1)
    target = np.array([0.0, 0.1, 2.5])
    x, y = _grounded(camera, target)
    found = locate(boxes_scene, 1, x=x, y=y, label="white box")
    assert np.linalg.norm(np.array(found.position_world) - target) < 0.01 * boxes_scene.radius
    assert found.distance == pytest.approx(np.linalg.norm(target - camera.t), rel=0.02)
    assert found.direction.forward > 0.99 and found.support == 1
    assert found.to_json()["point"] == "P1" and "P1 (white box)" in found.sentence()


def test_locate_returns_the_occluder_not_the_object_behind_it(boxes_scene):
    # Behind the white box (z 2.5..3.5) stands the wall at z = 8: pointing through the box
    # finds the box's front face, the surface that camera sees.
    camera = boxes_scene.camera(1)
    x, y = _grounded(camera, np.array([0.0, 0.0, 8.0]))
    found = locate(boxes_scene, 1, x=x, y=y)
    assert found.position_world[2] == pytest.approx(2.5, abs=0.05)


def test_a_box_gives_the_median_and_extent_of_what_it_covers(boxes_scene):
    camera = boxes_scene.camera(1)
    low = _grounded(camera, np.array([-0.6, -0.8, 2.5]))
    high = _grounded(camera, np.array([0.6, 1.0, 2.5]))
    found = locate(boxes_scene, 1, box=(low[0], low[1], high[0], high[1]), label="box")
    assert found.position_world[2] == pytest.approx(2.5, abs=0.05)
    assert abs(found.position_world[0]) < 0.1 and found.support >= 3
    extent = found.extent
    assert extent is not None and 0.3 < extent[0] < 0.7  # the central half of 1.2 wide


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ({"x": 500, "y": 2}, "no surface"),  # the sky above the wall: background
        ({"x": 1200, "y": 500}, "outside the image"),
        ({"x": float("nan"), "y": 500}, "a number"),
        ({"x": 10**400, "y": 500}, "a number"),  # math.isfinite would overflow
        ({"x": 500}, "either x and y"),
        ({"box": (0, 0, 1, 1)}, "fewer than 3"),
    ],
)
def test_locate_refuses_what_it_cannot_point_at(boxes_scene, arguments, message):
    with pytest.raises(InvalidInputError, match=message):
        locate(boxes_scene, 1, **arguments)


def test_measure_distances_and_the_facing_frame_left_and_right():
    from think3d.spatial import Place, measure

    # Camera 1 looks along -z (turned 180°): in its own frame "left" and "right" are mirrored
    # relative to someone at the sofa facing the TV at +z.
    cameras = [_camera([0, 0, 6], _yawed(180.0)), _camera([1, 0, 6], _yawed(180.0))]
    scene = _scene(cameras)
    sofa = Place("P1", (0.0, 0.0, 0.0))
    tv = Place("P2", (0.0, 0.0, 5.0))
    lamp = Place("P3", (-2.0, 0.0, 3.0))  # left of the line sofa → TV
    facing = measure(scene, sofa, lamp, facing=tv)
    assert facing.distance == pytest.approx(np.hypot(2, 3), abs=1e-9)
    assert facing.direction.right == pytest.approx(-2.0, abs=1e-9)
    assert facing.direction.forward == pytest.approx(3.0, abs=1e-9)
    assert facing.angle == pytest.approx(-np.degrees(np.arctan2(2, 3)), abs=1e-6)
    assert "to the left" in facing.sentence()
    # Without `facing`, camera 1's frame: the mirrored reading, said as such.
    plain = measure(scene, sofa, lamp)
    assert plain.direction.right == pytest.approx(2.0, abs=1e-9) and plain.angle > 0
    assert "in camera 1's frame" in plain.sentence()
    assert set(facing.to_json()) == {"from", "to", "facing", "distance", "direction", "angle",
                                     "units"}  # fmt: skip
    # Camera places: their centres.
    between = measure(scene, Place.of_camera(scene, 1), Place.of_camera(scene, 2))
    assert between.distance == pytest.approx(1.0, abs=1e-9)
    with pytest.raises(InvalidInputError, match="straight above or below"):
        measure(scene, sofa, lamp, facing=Place("P4", (0.0, -3.0, 0.0)))


def test_the_visible_points_are_the_renderers_index_buffer(boxes_scene):
    # locate reads what a splat-1 render shows without rendering the whole image: the same
    # points, pixel window by pixel window.
    from think3d.render import RenderOptions, render_points
    from think3d.spatial import _visible_points

    for number in (1, 5, 6):
        camera = boxes_scene.camera(number)
        index = render_points(boxes_scene.points, boxes_scene.colors, camera,
                              render_options=RenderOptions(splat=1)).index  # fmt: skip
        whole = _visible_points(boxes_scene, camera, (0, camera.height), (0, camera.width))
        assert np.array_equal(whole, np.unique(index[index >= 0]))
        window = _visible_points(boxes_scene, camera, (10, 30), (40, 70))
        part = index[10:30, 40:70]
        assert np.array_equal(window, np.unique(part[part >= 0]))


PATCHES = {  # colour → centre (x, z) of a 0.6 x 0.6 patch on the floor (y = 1, y is down)
    (255, 0, 0): (2.0, 3.0),
    (0, 0, 255): (-2.5, 1.0),
    (0, 255, 0): (0.5, 5.5),
}


def _patch_scene(tilt: np.ndarray | None = None) -> Scene:
    """Coloured floor patches at known places, and two level cameras at one side (their
    glyphs stay clear of the patches): exact ground truth for the map."""
    grid = np.linspace(-0.3, 0.3, 31)
    points, colors = [], []
    for rgb, (x, z) in PATCHES.items():
        gx, gz = np.meshgrid(x + grid, z + grid)
        points.append(np.stack([gx.ravel(), np.ones(gx.size), gz.ravel()], axis=1))
        colors.append(np.tile(np.array(rgb, np.uint8), (gx.size, 1)))
    floor_x, floor_z = np.meshgrid(np.linspace(-4, 4, 81), np.linspace(-1, 7, 81))
    points.append(np.stack([floor_x.ravel(), np.full(floor_x.size, 1.05), floor_z.ravel()], 1))
    colors.append(np.full((floor_x.size, 3), 90, np.uint8))
    world = np.vstack(points)
    cameras = [_camera([0, 0, -1.0], np.eye(3)), _camera([1.0, 0, -1.0], _yawed(20.0))]
    if tilt is not None:
        world = world @ tilt.T
        cameras = [Camera(K=c.K, R=tilt @ c.R, t=tilt @ c.t, width=c.width, height=c.height)
                   for c in cameras]  # fmt: skip
    return Scene(points=world.astype(np.float32), colors=np.vstack(colors), cameras=tuple(cameras))


def _exact_centroid(image: np.ndarray, rgb) -> np.ndarray:
    rows, columns = np.nonzero(np.all(image == np.array(rgb, np.uint8), axis=-1))
    assert len(rows) > 10, f"{rgb} not on the map"
    return np.array([columns.mean(), rows.mean()])


def test_the_top_down_map_puts_objects_where_they_are_with_camera_1_looking_up():
    from think3d.spatial import top_down_map

    scene = _patch_scene()
    mapped = top_down_map(scene, size=512)
    assert mapped.image.shape == (512, 512, 3)
    assert set(mapped.to_json()) == {"units_per_pixel", "orientation"}
    centres = {rgb: _exact_centroid(mapped.image, rgb) for rgb in PATCHES}
    for rgb, (x, z) in PATCHES.items():
        (expected,), _ = mapped.camera.project(np.array([[x, 1.0, z]]))
        assert np.linalg.norm(centres[rgb] - expected) < 2.0, rgb
    red, blue, green = (centres[c] for c in PATCHES)
    # Camera 1 looks along +z with +x to its right: right is the image's right, ahead is up.
    assert red[0] > blue[0] and green[1] < red[1] < blue[1]
    # The reported scale: red and blue are 4.5 apart along x and 2.0 along z.
    assert (red[0] - blue[0]) * mapped.units_per_pixel == pytest.approx(4.5, rel=0.01)
    assert (blue[1] - red[1]) * mapped.units_per_pixel == pytest.approx(2.0, rel=0.01)


def test_a_tilted_scene_maps_level():
    from think3d.spatial import top_down_map

    roll = np.radians(20.0)
    tilt = np.array([[np.cos(roll), -np.sin(roll), 0], [np.sin(roll), np.cos(roll), 0], [0, 0, 1]])
    level, rolled = (
        top_down_map(_patch_scene(), size=256),
        top_down_map(_patch_scene(tilt), size=256),
    )
    assert rolled.units_per_pixel == pytest.approx(level.units_per_pixel, rel=1e-6)
    for rgb in PATCHES:
        assert (
            np.linalg.norm(_exact_centroid(level.image, rgb) - _exact_centroid(rolled.image, rgb))
            < 0.5
        )


def test_named_points_appear_on_the_map(boxes_scene):
    from think3d.draw import _MARKER_COLOR
    from think3d.spatial import top_down_map

    camera = boxes_scene.camera(1)
    x, y = _grounded(camera, np.array([0.0, 0.1, 2.5]))
    point = locate(boxes_scene, 1, x=x, y=y, name="P1")
    plain = top_down_map(boxes_scene, size=256)
    marked = top_down_map(boxes_scene, (Place.of_point(point),), size=256)
    marker = np.all(marked.image == np.array(_MARKER_COLOR, np.uint8), axis=-1)
    assert marker.sum() > 20 and not np.all(plain.image == np.array(_MARKER_COLOR), axis=-1).any()
    (u, v), _ = (value[0] for value in marked.camera.project(np.array([point.position_world])))
    rows, columns = np.nonzero(marker)
    assert abs(np.median(columns) - u) < 20 and abs(np.median(rows) - v) < 30
