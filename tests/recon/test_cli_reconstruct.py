"""`think3d reconstruct` end to end in a subprocess."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from think3d import load_scene

from ..test_cli import think3d
from .test_colmap import textured_views


@pytest.fixture
def pinhole_checkpoint(pinhole_pi3, tmp_path: Path) -> Path:
    from safetensors.torch import save_file

    path = tmp_path / "pinhole.safetensors"
    save_file({k: v.contiguous() for k, v in pinhole_pi3.state_dict().items()}, str(path))
    return path


def test_colmap_images_then_a_cache_hit(tmp_path: Path):
    pytest.importorskip("pycolmap")
    images, _ = textured_views(4)
    paths = []
    for k, image in enumerate(images):
        paths.append(str(tmp_path / f"view_{k}.png"))
        Image.fromarray(image).save(paths[-1])
    args = [
        "reconstruct",
        *paths,
        "--backend",
        "colmap",
        "--cache-dir",
        str(tmp_path / "cache"),
        "-o",
        str(tmp_path / "scene.npz"),
    ]
    first = think3d(*args, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    assert "cache miss" in first.stdout and "4 cameras" in first.stdout
    second = think3d(*args, cwd=tmp_path)
    assert second.returncode == 0 and "cache hit" in second.stdout
    assert load_scene(tmp_path / "scene.npz").num_cameras == 4


def test_pi3_from_video_frames(pinhole_checkpoint: Path, shared_copy, tmp_path: Path):
    video = shared_copy("video/house.mp4")
    out = tmp_path / "video.npz"
    result = think3d(
        "reconstruct",
        "--video",
        str(video),
        "--frames",
        "3",
        "--weights",
        str(pinhole_checkpoint),
        "--device",
        "cpu",
        "--conf-threshold",
        "0",
        "--max-points",
        "20000",
        "--no-cache",
        "-o",
        str(out),
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    scene = load_scene(out)
    assert scene.num_cameras == 3 and 0 < scene.num_points <= 20000
    np.testing.assert_allclose(scene.camera(1).c2w, np.eye(4), atol=1e-5)
    assert scene.source["backend"] == "pi3"


def test_missing_weights_offline_is_one_clear_line(tmp_path: Path, monkeypatch):
    image = tmp_path / "a.png"
    Image.new("RGB", (28, 28), (10, 20, 30)).save(image)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hub"))
    monkeypatch.delenv("THINK3D_PI3_WEIGHTS", raising=False)
    result = think3d("reconstruct", str(image), "-o", str(tmp_path / "s.npz"), cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.startswith("error:") and "Traceback" not in result.stderr
    assert "--weights" in result.stderr and "yyfz233/Pi3" in result.stderr


def test_images_or_video_but_not_both(tmp_path: Path):
    result = think3d("reconstruct", "-o", str(tmp_path / "s.npz"), cwd=tmp_path)
    assert result.returncode == 2 and "either IMAGES" in result.stderr


def test_da3_images_then_a_cache_hit_and_missing_weights_say_where_to_get_them(tmp_path: Path):
    from .tiny_da3 import write_tiny

    weights = write_tiny(tmp_path / "da3.safetensors")
    rng = np.random.default_rng(1)
    paths = []
    for k in range(3):
        paths.append(str(tmp_path / f"view_{k}.png"))
        Image.fromarray(rng.integers(0, 255, (96, 128, 3), dtype=np.uint8)).save(paths[-1])
    args = [
        "reconstruct",
        *paths,
        "--backend",
        "da3",
        "--weights",
        str(weights),
        "--device",
        "cpu",
        "--cache-dir",
        str(tmp_path / "cache"),
        "-o",
        str(tmp_path / "scene.npz"),
    ]
    first = think3d(*args, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    assert "cache miss" in first.stdout and "3 cameras" in first.stdout
    assert "cache hit" in think3d(*args, cwd=tmp_path).stdout
    scene = load_scene(tmp_path / "scene.npz")
    assert scene.source["backend"] == "da3" and scene.num_cameras == 3
    missing = think3d(
        *args[:-6], "-o", str(tmp_path / "x.npz"), "--weights", "nope.safetensors", cwd=tmp_path
    )
    assert (
        missing.returncode == 2 and "DA3-SMALL" in missing.stderr and "Apache-2.0" in missing.stderr
    )
