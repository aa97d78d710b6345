"""Scene model: validation, .npz round trip, PLY and JSON export, RGB-D back-projection."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from plyfile import PlyData

from think3d import Camera, Scene, load_scene, scene_from_rgbd
from think3d.errors import InvalidInputError, SceneFileError
from think3d.synthetic import Box, pinhole, raycast


def small_scene(n: int = 50, conf: bool = True) -> Scene:
    rng = np.random.default_rng(1)
    cams = (
        Camera(K=pinhole(32, 24), R=np.eye(3), t=np.zeros(3), width=32, height=24),
        Camera(
            K=pinhole(40, 30, 50),
            R=np.diag([-1.0, 1.0, -1.0]),
            t=np.array([0.5, 0, 3]),
            width=40,
            height=30,
        ),
    )
    return Scene(
        points=rng.normal(size=(n, 3)).astype(np.float32),
        colors=rng.integers(0, 256, size=(n, 3), dtype=np.uint8),
        cameras=cams,
        conf=rng.random(n).astype(np.float16) if conf else None,
        source={"backend": "test", "settings": {"threshold": 0.1}, "hashes": ["ab", "cd"]},
    )


@pytest.mark.parametrize("conf", [True, False])
def test_npz_round_trip_is_bit_exact(tmp_path: Path, conf: bool):
    scene = small_scene(conf=conf)
    loaded = load_scene(scene.save(tmp_path / "scene.npz"))
    assert loaded.points.tobytes() == scene.points.tobytes()
    assert loaded.colors.tobytes() == scene.colors.tobytes()
    assert loaded.points.dtype == np.float32 and loaded.colors.dtype == np.uint8
    if conf:
        assert loaded.conf is not None and loaded.conf.dtype == np.float16
        assert loaded.conf.tobytes() == scene.conf.tobytes()
    else:
        assert loaded.conf is None
    assert loaded.source == scene.source
    for a, b in zip(loaded.cameras, scene.cameras, strict=True):
        assert a.K.tobytes() == b.K.tobytes() and a.c2w.tobytes() == b.c2w.tobytes()
        assert (a.width, a.height) == (b.width, b.height)


def test_npz_layout_matches_the_design(tmp_path: Path):
    path = small_scene().save(tmp_path / "scene.npz")
    with np.load(path, allow_pickle=False) as data:
        assert data["points"].shape == (50, 3) and data["points"].dtype == np.float32
        assert data["colors"].dtype == np.uint8 and data["conf"].dtype == np.float16
        assert data["K"].shape == (2, 3, 3) and data["c2w"].shape == (2, 4, 4)
        np.testing.assert_array_equal(data["image_size"], [[32, 24], [40, 30]])  # (W, H)
        assert json.loads(str(data["source"]))["backend"] == "test"


def rewrite(path: Path, **changes) -> Path:
    with np.load(path, allow_pickle=False) as data:
        arrays = dict(data)
    for key, value in changes.items():
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    out = path.with_name("changed.npz")
    np.savez(out, **arrays)
    return out


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"points": np.zeros((50, 2), np.float32)}, "points"),
        ({"points": np.full((50, 3), np.nan, np.float32)}, "points"),
        (
            {
                "points": np.zeros((0, 3), np.float32),
                "colors": np.zeros((0, 3), np.uint8),
                "conf": np.zeros(0, np.float16),
            },
            "points",
        ),
        ({"colors": np.zeros((49, 3), np.uint8)}, "colors"),
        ({"colors": np.full((50, 3), 300, np.int32)}, "colors"),
        ({"conf": np.zeros(7, np.float16)}, "conf"),
        ({"K": np.zeros((3, 3, 3))}, "c2w"),  # 3 intrinsics for 2 poses
        ({"K": np.zeros((2, 3, 3))}, "K"),  # zero focal length
        ({"c2w": np.tile(np.eye(4) * 2, (2, 1, 1))}, "R"),  # not a rotation
        ({"c2w": np.full((2, 4, 4), np.inf)}, "c2w"),
        ({"image_size": np.zeros((2, 3), np.int32)}, "image_size"),
        ({"c2w": None}, "c2w"),
        ({"source": np.asarray("{not json")}, "source"),
    ],
)
def test_invalid_scene_files_name_the_field(tmp_path: Path, changes, field):
    path = rewrite(small_scene().save(tmp_path / "scene.npz"), **changes)
    with pytest.raises(SceneFileError, match=field) as error:
        load_scene(path)
    assert str(path) in str(error.value)
    assert isinstance(error.value, ValueError)


def test_unreadable_and_missing_files(tmp_path: Path):
    broken = tmp_path / "broken.npz"
    data = small_scene().save(tmp_path / "ok.npz").read_bytes()
    broken.write_bytes(data[: len(data) // 2])
    with pytest.raises(SceneFileError, match=r"broken\.npz"):
        load_scene(broken)
    with pytest.raises(SceneFileError, match="no such scene file"):
        load_scene(tmp_path / "absent.npz")
    with zipfile.ZipFile(tmp_path / "other.npz", "w") as archive:
        archive.writestr("hello.txt", "hi")
    with pytest.raises(SceneFileError, match="missing field"):
        load_scene(tmp_path / "other.npz")


def test_save_is_atomic_and_leaves_no_temporary_files(tmp_path: Path):
    scene = small_scene()
    path = scene.save(tmp_path / "a" / "scene.npz")
    scene.save(path)  # overwrite in place
    assert sorted(p.name for p in path.parent.iterdir()) == ["scene.npz"]


def test_scene_constructor_validation():
    scene = small_scene()
    with pytest.raises(InvalidInputError, match="cameras"):
        Scene(points=scene.points, colors=scene.colors, cameras=())
    with pytest.raises(InvalidInputError, match="source"):
        Scene(
            points=scene.points,
            colors=scene.colors,
            cameras=scene.cameras,
            source={"bad": object()},
        )
    with pytest.raises(InvalidInputError, match="R"):
        Camera(
            K=np.eye(3) * [1, 1, 1], R=np.diag([1.0, 1.0, -1.0]), t=np.zeros(3), width=4, height=4
        )
    with pytest.raises(InvalidInputError, match="width"):
        Camera(K=pinhole(4, 4), R=np.eye(3), t=np.zeros(3), width=0, height=4)


def test_cameras_are_numbered_from_one():
    scene = small_scene()
    assert scene.camera(1) is scene.cameras[0]
    assert scene.camera(2) is scene.cameras[1]
    with pytest.raises(InvalidInputError, match=r"1\.\.2"):
        scene.camera(0)
    with pytest.raises(InvalidInputError):
        scene.camera(True)  # a bool is not a camera number


def test_scene_arrays_are_read_only():
    scene = small_scene()
    with pytest.raises(ValueError):
        scene.points[0, 0] = 1.0


def test_ply_export_is_readable(tmp_path: Path):
    scene = small_scene()
    ply = PlyData.read(str(scene.export_ply(tmp_path / "cloud.ply")))
    vertex = ply["vertex"]
    assert ply.text is False and vertex.count == scene.num_points
    np.testing.assert_array_equal(
        np.stack([vertex["x"], vertex["y"], vertex["z"]], 1), scene.points
    )
    np.testing.assert_array_equal(
        np.stack([vertex["red"], vertex["green"], vertex["blue"]], 1), scene.colors
    )


def test_cameras_json_export(tmp_path: Path):
    scene = small_scene()
    document = json.loads(scene.export_cameras_json(tmp_path / "cameras.json").read_text())
    cams = document["cameras"]
    assert [c["number"] for c in cams] == [1, 2]
    np.testing.assert_allclose(cams[1]["c2w"], scene.cameras[1].c2w)
    np.testing.assert_allclose(cams[1]["forward"], [0, 0, -1])
    assert "OpenCV" in document["convention"]


def test_rgbd_back_projection_is_exact():
    camera = Camera(
        K=pinhole(40, 30, 70), R=np.eye(3), t=np.array([0.0, 0.0, -1.0]), width=40, height=30
    )
    wall = Box((-10, -10, 2.0), (10, 10, 3.0), color=(10, 200, 30))
    image, depth = raycast([wall], camera)
    scene = scene_from_rgbd([image], [depth], [camera])
    assert scene.num_points == 40 * 30
    np.testing.assert_allclose(scene.points[:, 2], 2.0, atol=1e-6)  # the wall plane z = 2
    # Pixel (u, v) = (0, 0) lies on the ray through K⁻¹ [0, 0, 1], at camera depth 3.
    corner = np.linalg.inv(camera.K) @ [0, 0, 1] * 3.0 + camera.t
    np.testing.assert_allclose(scene.points[0], corner, atol=1e-5)
    assert (scene.colors == image.reshape(-1, 3)).all()
    uv, _ = camera.project(scene.points)
    np.testing.assert_allclose(uv[41], [1, 1], atol=1e-4)


def test_rgbd_skips_invalid_depth_and_checks_sizes():
    camera = Camera(K=pinhole(8, 6), R=np.eye(3), t=np.zeros(3), width=8, height=6)
    image = np.zeros((6, 8, 3), np.uint8)
    depth = np.ones((6, 8))
    depth[0, :] = 0
    depth[1, :] = np.nan
    assert scene_from_rgbd([image], [depth], [camera]).num_points == 32
    with pytest.raises(InvalidInputError, match="depths"):
        scene_from_rgbd([image], [np.ones((5, 8))], [camera])
    with pytest.raises(InvalidInputError, match="one of each"):
        scene_from_rgbd([image], [], [camera])
    with pytest.raises(InvalidInputError, match="points"):
        scene_from_rgbd([image], [np.zeros((6, 8))], [camera])  # nothing valid: empty cloud


def test_robust_center_ignores_outliers():
    rng = np.random.default_rng(0)
    points = rng.normal([1.0, 2.0, 3.0], 0.1, size=(1000, 3))
    points[:20] = 1e4  # 2 % far outliers
    scene = Scene(
        points=points, colors=np.zeros((1000, 3), np.uint8), cameras=small_scene().cameras
    )
    np.testing.assert_allclose(scene.center, [1, 2, 3], atol=0.05)


def test_median_and_quantile_are_numpys_to_the_bit():
    """scene.median / scene.quantile replace np.median / np.quantile on the render path (they
    import numpy.ma on first use, 20 ms before a first frame); the results must not move."""
    from think3d.scene import median, quantile

    rng = np.random.default_rng(5)
    for trial in range(400):
        n = int(rng.integers(1, 300))
        values = rng.normal(size=(n, 3)) * 10 ** rng.uniform(-3, 3)
        if trial % 5 == 0:
            values = np.round(values, 1)  # ties
        assert np.array_equal(median(values), np.median(values, axis=0))
        assert np.array_equal(median(values[:, 0]), np.median(values[:, 0]))
        for q in (0.0, 0.5, 0.9, 1.0, float(rng.random())):
            assert quantile(values[:, 1], q) == float(np.quantile(values[:, 1], q))
