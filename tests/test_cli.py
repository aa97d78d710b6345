"""The `think3d` command, run end to end in a subprocess as a user would."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from think3d import load_scene


def think3d(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "think3d", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("cli")
    result = think3d(
        "demo-scene", "-o", "demo.npz", "--width", "160", "--height", "120", cwd=folder
    )
    assert result.returncode == 0, result.stderr
    assert "4 cameras" in result.stdout
    return folder / "demo.npz"


def test_demo_scene_is_a_valid_scene(demo: Path):
    scene = load_scene(demo)
    assert scene.num_cameras == 4 and scene.num_points > 10_000
    np.testing.assert_allclose(scene.camera(1).c2w, np.eye(4), atol=1e-12)


def test_render_writes_the_requested_view(demo: Path):
    out = demo.parent / "view.png"
    result = think3d(
        "render",
        str(demo),
        "--camera",
        "2",
        "--mode",
        "global",
        "--azimuth",
        "45",
        "--elevation",
        "30",
        "-o",
        str(out),
        cwd=demo.parent,
    )
    assert result.returncode == 0, result.stderr
    with Image.open(out) as image:
        assert image.mode == "RGB" and image.size == (512, 384)
        assert np.asarray(image).std() > 10  # not a blank image


def test_render_ego_jpeg_and_size(demo: Path):
    out = demo.parent / "ego.jpg"
    result = think3d(
        "render",
        str(demo),
        "--camera",
        "1",
        "--mode",
        "ego",
        "--azimuth",
        "-30",
        "--size",
        "200",
        "-o",
        str(out),
        cwd=demo.parent,
    )
    assert result.returncode == 0, result.stderr
    with Image.open(out) as image:
        assert image.format == "JPEG" and image.size == (200, 150)


def test_views_writes_a_contact_sheet(demo: Path):
    out = demo.parent / "sheet.png"
    result = think3d("views", str(demo), "-o", str(out), "--tile", "96", cwd=demo.parent)
    assert result.returncode == 0, result.stderr
    with Image.open(out) as image:
        width, height = image.size
    assert width == 6 * 96 and height > 4 * 72


def test_export_writes_ply_and_cameras(demo: Path):
    ply, cams = demo.parent / "cloud.ply", demo.parent / "cams.json"
    result = think3d(
        "export", str(demo), "--ply", str(ply), "--cameras", str(cams), cwd=demo.parent
    )
    assert result.returncode == 0, result.stderr
    assert ply.read_bytes().startswith(b"ply\nformat binary_little_endian")
    assert len(json.loads(cams.read_text())["cameras"]) == 4


def test_info_summarises(demo: Path):
    result = think3d("info", str(demo), cwd=demo.parent)
    assert result.returncode == 0, result.stderr
    assert "demo_room" in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["render", "missing.npz", "-o", "x.png"], "no such scene file"),
        (["render", "{demo}", "--camera", "9", "-o", "x.png"], "cameras 1..4"),
        (["render", "{demo}", "--azimuth", "270", "-o", "x.png"], "azimuth"),
        (["render", "{demo}", "--mode", "orbit", "-o", "x.png"], "global' or 'ego"),
        (["render", "{demo}", "-o", "x.gif"], "unsupported image suffix"),
        (["export", "{demo}"], "nothing to export"),
    ],
)
def test_errors_are_one_clear_line_without_traceback(demo: Path, args, message):
    result = think3d(*[a.replace("{demo}", str(demo)) for a in args], cwd=demo.parent)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().startswith("error:")


def test_render_with_paper_views_is_eq3_and_eq4(demo: Path):
    from think3d import ViewOptions, render_view

    out = demo.parent / "paper.png"
    args = ["render", str(demo), "--camera", "2", "--mode", "global", "--azimuth", "30"]
    result = think3d(*args, "--views", "paper", "--size", "128", "-o", str(out), cwd=demo.parent)
    assert result.returncode == 0, result.stderr
    expected = render_view(
        load_scene(demo), 2, "global", 30, 0, 128, view_options=ViewOptions.paper()
    )
    with Image.open(out) as image:
        np.testing.assert_array_equal(np.asarray(image), expected.image)
    ours = render_view(load_scene(demo), 2, "global", 30, 0, 128)
    assert not np.array_equal(ours.image, expected.image)
    bad = think3d(*args, "--views", "paper", "--fov", "90", "-o", str(out), cwd=demo.parent)
    assert bad.returncode == 2 and "--fov" in bad.stdout + bad.stderr
