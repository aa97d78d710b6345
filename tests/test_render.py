"""The renderer: exactness against the NumPy reference, z-buffer, splats, culling, glyphs."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from think3d import RenderOptions, RenderResult, render_points, render_view
from think3d.errors import InvalidInputError
from think3d.geometry import ViewOptions
from think3d.images import encode_image
from think3d.render import render_scene
from think3d.scene import Camera, scene_from_rgbd
from think3d.synthetic import pinhole, raycast

from .conftest import sense_boxes
from .reference_renderer import reference_render


def camera_at_origin(width: int = 64, height: int = 48, fov: float = 60.0) -> Camera:
    return Camera(
        K=pinhole(width, height, fov), R=np.eye(3), t=np.zeros(3), width=width, height=height
    )


def random_cloud(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    points = rng.uniform([-2, -2, -1], [2, 2, 6], size=(n, 3)).astype(np.float32)
    colors = rng.integers(0, 256, size=(n, 3), dtype=np.uint8)
    return points, colors


def assert_matches_reference(
    points: np.ndarray, colors: np.ndarray, splat: int, point_size: float
) -> RenderResult:
    """Render from the origin (71 x 53 px, splats up to 7) and require the NumPy reference's
    index and image exactly; returns the render."""
    camera = camera_at_origin(71, 53)
    options = RenderOptions(splat=splat, point_size=point_size or None, max_splat=7)
    result = render_points(points, colors, camera, render_options=options)
    image, index = reference_render(
        points, colors, camera, splat=splat, point_size=point_size, max_splat=7
    )
    np.testing.assert_array_equal(result.index, index)
    np.testing.assert_array_equal(result.image, image)
    return result


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(
    ("splat", "point_size"), [(1, 0.0), (3, 0.0), (2, 0.0), (1, 0.05), (2, 0.2)]
)
def test_kernel_matches_reference_pixel_for_pixel(seed: int, splat: int, point_size: float):
    points, colors = random_cloud(3000, seed)
    # Duplicate some points so exact depth ties are exercised (lower index must win).
    points[1::7] = points[::7][: len(points[1::7])]
    assert_matches_reference(points, colors, splat, point_size)


@pytest.mark.parametrize("threads", [2, 3])
@pytest.mark.parametrize(("splat", "point_size"), [(1, 0.0), (3, 0.0), (2, 0.2)])
def test_parallel_render_is_identical_to_the_reference(monkeypatch, threads, splat, point_size):
    """The threaded path (shares of the cloud, merged keys, filter and resolve by rows) gives
    the serial result exactly, ties across shares included."""
    from think3d import _raster as render

    monkeypatch.setattr(render, "_POINTS_PER_THREAD", 100)
    monkeypatch.setattr(render, "current_threads", lambda: threads)
    points, colors = random_cloud(3000, 7)
    # Copies of the first points at the end: every tie spans two shares, and the copy (the
    # higher index, in a later share) must lose.
    points[-500:] = points[:500]
    assert render._shares(len(points), threads) == threads
    result = assert_matches_reference(points, colors, splat, point_size)
    assert not np.isin(result.index, np.arange(2500, 3000)).any()


def test_threaded_renders_from_several_threads_at_once_do_not_interfere(monkeypatch):
    """Evaluation renders from worker threads; each render's own shares go to the shared
    pool. Every result equals the serial one."""
    from concurrent.futures import ThreadPoolExecutor

    from think3d import _raster as render

    points, colors = random_cloud(4000, 9)
    cameras = [
        Camera(K=camera_at_origin(64, 48).K, R=np.eye(3), t=np.array([0.1 * k, 0.0, -0.3 * k]),
               width=64, height=48)
        for k in range(6)
    ]  # fmt: skip
    serial = [render_points(points, colors, c, render_options=RenderOptions(splat=3))
              for c in cameras]  # fmt: skip
    monkeypatch.setattr(render, "_POINTS_PER_THREAD", 100)
    monkeypatch.setattr(render, "current_threads", lambda: 2)
    with ThreadPoolExecutor(3) as pool:
        threaded = list(pool.map(
            lambda c: render_points(points, colors, c, render_options=RenderOptions(splat=3)),
            cameras * 4,
        ))  # fmt: skip
    for k, result in enumerate(threaded):
        np.testing.assert_array_equal(result.index, serial[k % 6].index)
        np.testing.assert_array_equal(result.image, serial[k % 6].image)


def test_equal_depths_go_to_the_lower_index():
    """The tie rule: of points at exactly the same depth in one pixel, the lowest index is
    drawn, whatever the order they come in."""
    camera = camera_at_origin()
    points = np.array([[0.0, 0.0, 3.0]] * 4, dtype=np.float32)
    colors = np.array([[10, 0, 0], [20, 0, 0], [30, 0, 0], [40, 0, 0]], dtype=np.uint8)
    center = (camera.height // 2, camera.width // 2)
    assert render_points(points, colors, camera).index[center] == 0
    shuffled = render_points(points[::-1].copy(), colors[::-1].copy(), camera)
    assert shuffled.index[center] == 0 and tuple(shuffled.image[center]) == (40, 0, 0)


def test_a_kept_result_never_changes_when_later_renders_reuse_memory():
    """Renders recycle the memory of results nobody holds any more; a result still held (or
    any one of its arrays, or a view of one) is never written again."""
    points, colors = random_cloud(3000, 11)
    camera = camera_at_origin(64, 48)
    other = Camera(K=camera.K, R=camera.R, t=np.array([0.3, 0.0, -0.5]), width=64, height=48)
    kept = render_points(points, colors, camera)
    image_only = render_points(points, colors, other).image
    depth_view = render_points(points, colors, camera).depth[::2]
    copies = (kept.image.copy(), kept.depth.copy(), kept.index.copy(), image_only.copy(),
              depth_view.copy())  # fmt: skip
    for _ in range(12):  # more renders than the blocks a thread keeps, dropped at once
        render_points(points, colors, other)
    dropped = render_points(points, colors, other)
    del dropped
    again = render_points(points, colors, camera)
    for before, now in zip(
        copies, (kept.image, kept.depth, kept.index, image_only, depth_view), strict=True
    ):
        np.testing.assert_array_equal(before, now)
    np.testing.assert_array_equal(again.image, kept.image)
    assert not np.shares_memory(again.image, kept.image)


def test_near_point_occludes_far_point_regardless_of_order():
    camera = camera_at_origin()
    near = [0.0, 0.0, 2.0]
    far = [0.0, 0.0, 4.0]
    colors = np.array([[255, 0, 0], [0, 0, 255]], dtype=np.uint8)
    center = (camera.height // 2, camera.width // 2)
    for points, winner in (([near, far], 0), ([far, near], 1)):
        result = render_points(np.array(points, dtype=np.float32), colors, camera)
        assert result.index[center] == winner
        assert tuple(result.image[center]) == tuple(colors[winner])
        assert result.depth[center] == pytest.approx(2.0)


@pytest.mark.parametrize("splat", [1, 3, 5])
def test_splat_covers_a_square_of_the_given_side(splat: int):
    camera = camera_at_origin(41, 41)
    # A point exactly on the principal point lands in the center pixel (20, 20).
    result = render_points(
        np.array([[0, 0, 3.0]], np.float32),
        np.array([[9, 9, 9]], np.uint8),
        camera,
        render_options=RenderOptions(splat=splat),
    )
    rows, cols = np.nonzero(result.mask)
    assert result.mask.sum() == splat * splat
    assert rows.min() == 20 - splat // 2 and rows.max() == 20 + splat // 2
    assert cols.min() == 20 - splat // 2 and cols.max() == 20 + splat // 2


def test_points_behind_the_camera_and_outside_the_fov_are_culled():
    camera = camera_at_origin()
    points = np.array([[0, 0, -2.0], [0, 0, 0.0], [50, 0, 1.0], [0, -50, 1.0]], np.float32)
    result = render_points(points, np.full((4, 3), 200, np.uint8), camera)
    assert not result.mask.any()
    assert (result.image == 0).all()


@pytest.mark.parametrize(
    "points",
    [
        np.zeros((0, 3), np.float32),
        np.array([[0, 0, 2.0]], np.float32),
        np.array([[0, 0, -1.0], [1, 1, -3.0]], np.float32),
    ],
    ids=["empty", "one-point", "all-behind"],
)
def test_degenerate_clouds_give_a_valid_background_image(points: np.ndarray):
    camera = camera_at_origin(33, 17)
    colors = np.full((len(points), 3), 77, np.uint8)
    result = render_points(
        points, colors, camera, render_options=RenderOptions(background=(10, 20, 30))
    )
    assert result.image.shape == (17, 33, 3) and result.image.dtype == np.uint8
    assert (result.image[~result.mask] == (10, 20, 30)).all()
    assert result.mask.sum() == (9 if len(points) == 1 else 0)


def test_surface_pixels_never_equal_the_background():
    camera = camera_at_origin(16, 16)
    points = np.array([[0, 0, 2.0]], np.float32)
    result = render_points(points, np.array([[0, 0, 0]], np.uint8), camera)
    covered = result.image[result.mask]
    assert len(covered) == 9 and not (covered == 0).all(axis=1).any()


@pytest.mark.parametrize("size", [(200, 50), (50, 200), (1, 1), (513, 257)])
def test_non_square_and_odd_output_sizes(sense_scene, size):
    result = render_view(sense_scene, 1, "ego", 0, 0, size)
    assert result.image.shape == (size[1], size[0], 3)
    assert result.depth.shape == result.index.shape == (size[1], size[0])


def test_default_size_has_long_side_512(sense_scene):
    assert render_view(sense_scene, 1, "global").image.shape == (512, 512, 3)


def test_nan_points_are_skipped_not_drawn():
    camera = camera_at_origin()
    points = np.array([[np.nan, 0, 2.0], [0, 0, np.inf]], np.float32)
    result = render_points(points, np.full((2, 3), 50, np.uint8), camera)
    assert not result.mask.any()


def test_render_points_rejects_bad_input():
    camera = camera_at_origin()
    with pytest.raises(InvalidInputError, match="points_world"):
        render_points(np.zeros((4, 2)), np.zeros((4, 3), np.uint8), camera)
    with pytest.raises(InvalidInputError, match="colors"):
        render_points(np.zeros((4, 3)), np.zeros((5, 3), np.uint8), camera)
    with pytest.raises(InvalidInputError, match="splat"):
        RenderOptions(splat=0)


def rgbd_wall_scene():
    """One camera facing a textured wall at z = 2 that fills its view."""
    camera = camera_at_origin(96, 72, 60.0)
    from think3d.synthetic import Box

    image, depth = raycast([Box((-5, -5, 2), (5, 5, 3), checker=0.1)], camera)
    return scene_from_rgbd([image], [depth], [camera]), image


def test_rgbd_round_trip_reproduces_the_input_image():
    boxes = sense_boxes()
    camera = Camera(K=pinhole(120, 90, 80.0), R=np.eye(3), t=np.zeros(3), width=120, height=90)
    image, depth = raycast(boxes, camera)
    scene = scene_from_rgbd([image], [depth], [camera])
    result = render_view(
        scene,
        1,
        "global",
        0,
        0,
        (120, 90),
        view_options=ViewOptions(back_off=False),
        render_options=RenderOptions(splat=1),
        glyphs=False,
    )
    valid = np.isfinite(depth)  # pixels that saw a surface
    assert valid.mean() > 0.3
    assert result.mask[valid].mean() >= 0.95
    assert not result.mask[~valid].any()
    covered = result.mask & valid
    error = (result.image[covered].astype(float) - image[covered]) ** 2
    psnr = 10 * np.log10(255**2 / max(error.mean(), 1e-12))
    assert psnr >= 30
    # The paper-literal ego view with the anchor's own intrinsics is the same image.
    ego = render_view(
        scene,
        1,
        "ego",
        0,
        0,
        (120, 90),
        view_options=ViewOptions(ego_fov_deg=None),
        render_options=RenderOptions(splat=1),
    )
    np.testing.assert_array_equal(ego.image, result.image)


def hole_fraction(result) -> float:
    return 1.0 - result.coverage


def test_depth_dependent_splats_close_holes_when_zooming_in():
    scene, _ = rgbd_wall_scene()
    view = ViewOptions(zoom=4.0, back_off=False)
    holes = {
        name: hole_fraction(
            render_view(
                scene,
                1,
                "global",
                0,
                0,
                (96, 72),
                view_options=view,
                render_options=options,
                glyphs=False,
            )
        )
        for name, options in {
            "1px": RenderOptions(splat=1),
            "3px": RenderOptions(splat=3),
            "auto": RenderOptions(splat=1, point_size="auto"),
        }.items()
    }
    # At 4x zoom one input pixel spans ~4 output pixels: 1-px splats leave ~15/16 holes,
    # 3-px splats ~7/16.
    assert holes["1px"] > 0.85
    assert 0.2 < holes["3px"] < 0.6
    assert holes["auto"] < 0.02
    assert holes["auto"] < holes["3px"] < holes["1px"]


@pytest.mark.parametrize("options", [RenderOptions(), RenderOptions(splat=2, point_size=0.05)])
def test_render_scene_is_render_points_of_the_scene(sense_scene, options):
    camera = sense_scene.camera(2).resized(96, 72)
    expected = render_points(sense_scene.points, sense_scene.colors, camera, render_options=options)
    result = render_scene(sense_scene, camera, render_options=options)
    np.testing.assert_array_equal(result.image, expected.image)
    np.testing.assert_array_equal(result.index, expected.index)
    np.testing.assert_array_equal(result.depth, expected.depth)


def test_render_scene_takes_the_scenes_auto_point_size(sense_scene):
    camera = sense_scene.camera(1).resized(96, 72)
    auto = render_scene(sense_scene, camera, render_options=RenderOptions(point_size="auto"))
    size = 1.5 * sense_scene.point_spacing
    fixed = render_scene(sense_scene, camera, render_options=RenderOptions(point_size=size))
    np.testing.assert_array_equal(auto.image, fixed.image)


def test_point_size_auto_needs_a_scene():
    with pytest.raises(InvalidInputError, match="auto"):
        render_points(
            np.zeros((1, 3)),
            np.zeros((1, 3), np.uint8),
            camera_at_origin(),
            render_options=RenderOptions(point_size="auto"),
        )


def test_global_views_label_every_visible_camera(sense_scene):
    result = render_view(sense_scene, 5, "global", 0, 0, 512)
    assert {label.camera for label in result.labels} >= {1, 2, 3}
    for label in result.labels:
        box = result.image[label.top + 1 : label.bottom - 1, label.left + 1 : label.right - 1]
        fill = (255, 200, 0) if label.is_anchor else (255, 255, 255)
        assert (box == fill).all(axis=-1).mean() > 0.4  # the box's own color
        text_rows = np.nonzero((box == 0).all(axis=-1).any(axis=1))[0]
        assert text_rows.max() - text_rows.min() + 1 >= 14  # legible at 512 px
        assert label.bottom - label.top >= 14
    anchors = [label for label in result.labels if label.is_anchor]
    assert [label.camera for label in anchors] in ([], [5])


def test_anchor_is_highlighted(sense_scene):
    result = render_view(sense_scene, 1, "global", 0, 60, 512)
    anchors = [label for label in result.labels if label.is_anchor]
    assert [label.camera for label in anchors] == [1]
    label = anchors[0]
    box = result.image[label.top + 1 : label.bottom - 1, label.left + 1 : label.right - 1]
    assert (box == (255, 200, 0)).all(axis=-1).mean() > 0.4


def test_ego_views_have_no_glyphs_unless_asked(sense_scene):
    assert render_view(sense_scene, 1, "ego", 0, 0).labels == ()
    plain = render_view(sense_scene, 1, "global", 0, 30, glyphs=False)
    drawn = render_view(sense_scene, 1, "global", 0, 30)
    assert plain.labels == () and drawn.labels
    assert (plain.image != drawn.image).any()


@pytest.mark.parametrize("fmt", ["jpeg", "png"])
def test_encoded_images_decode_to_rgb(sense_scene, fmt):
    image = render_view(sense_scene, 1, "ego", 90, 0, 128).image
    data = encode_image(image, fmt)
    decoded = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
    assert decoded.shape == image.shape
    if fmt == "png":
        np.testing.assert_array_equal(decoded, image)
    else:
        assert np.abs(decoded.astype(int) - image).mean() < 8
