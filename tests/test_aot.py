"""The render kernels compiled ahead of time: the same results as the JIT, no numba import,
and a safe fallback when the module is missing or broken."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from types import ModuleType

import numpy as np
import pytest

from think3d import _aot, _kernels, draw
from think3d import _raster as render
from think3d.render import render_view
from think3d.synthetic import demo_room

from .test_render import assert_matches_reference, random_cloud


@pytest.fixture(scope="session")
def compiled() -> ModuleType:
    """The compiled module of the current kernels (built here when the install has not)."""
    if _aot.module_path() is None:
        pytest.skip("ahead-of-time kernels are built on Linux only")
    path = _aot.module_path()
    if not path.is_file():
        if not any(shutil.which(compiler) for compiler in ("cc", "gcc", "clang")):
            pytest.skip("no C compiler: the kernels cannot be compiled ahead of time here")
        _aot.build()
    module = _aot._load(path)
    assert module is not None
    return module


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize(("splat", "point_size"), [(1, 0.0), (3, 0.0), (2, 0.2)])
def test_compiled_kernels_match_the_reference(monkeypatch, compiled, threads, splat, point_size):
    monkeypatch.setattr(render, "kernels", lambda: compiled)
    monkeypatch.setattr(render, "_POINTS_PER_THREAD", 100)
    monkeypatch.setattr(render, "current_threads", lambda: threads)
    points, colors = random_cloud(3000, 3)
    points[1::7] = points[::7][: len(points[1::7])]  # exact depth ties
    assert_matches_reference(points, colors, splat, point_size)


def test_compiled_and_jit_views_are_identical(monkeypatch, compiled):
    """Whole views, glyphs and labels included."""
    scene = demo_room(96, 72)
    views = [("global", 40.0, 25.0), ("ego", -30.0, 10.0), ("global", 180.0, 80.0)]

    def render_all() -> list[np.ndarray]:
        return [render_view(scene, 2, *view, 200).image for view in views]

    for module in (render, draw):  # the rasteriser and the glyphs' lines
        monkeypatch.setattr(module, "kernels", lambda: _kernels)
    jit = render_all()
    for module in (render, draw):
        monkeypatch.setattr(module, "kernels", lambda: compiled)
    for a, b in zip(render_all(), jit, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_render_with_the_compiled_kernels_never_imports_numba(compiled):
    code = (
        "import sys; from think3d import render_view; from think3d.synthetic import demo_room;"
        "render_view(demo_room(48, 36), 1, 'global', 30, 20, 128);"
        "print('numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_jit_is_forced_by_the_environment(monkeypatch, compiled):
    monkeypatch.setenv("THINK3D_KERNELS", "jit")
    _aot.kernels.cache_clear()
    try:
        assert _aot.kernels() is _kernels
    finally:
        _aot.kernels.cache_clear()


def _kernels_chosen(tmp_path, module_bytes: bytes | None, digest: str | None) -> tuple[int, str]:
    """A fresh process whose only candidate module has these bytes and this recorded digest:
    its exit status and the kernels it rendered with."""
    name = _aot.module_path().name
    cache = tmp_path / "numba"
    cache.mkdir(exist_ok=True)
    if module_bytes is not None:
        (cache / name).write_bytes(module_bytes)
    if digest is not None:
        (cache / (name + ".blake2b")).write_text(digest)
    script = (
        "from pathlib import Path\n"
        "from think3d import _aot\n"
        f"_aot._PACKAGE = Path({str(tmp_path / 'package')!r})\n"
        "from think3d.render import render_view\n"
        "from think3d.synthetic import demo_room\n"
        "render_view(demo_room(32, 24), 1, 'global', 30.0, 20.0, 64)\n"
        "print(_aot.kernels_in_use())\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "XDG_CACHE_HOME": str(tmp_path / "x")}
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    return done.returncode, done.stdout.strip() + done.stderr


def test_a_broken_or_foreign_module_falls_back_to_the_jit(compiled, tmp_path):
    """A truncated or foreign file under the module's name is not loaded (a truncated one
    killed the process with SIGBUS), and renders work."""
    path = _aot.module_path()
    real = path.read_bytes()
    digest = _aot._digest_path(path).read_text()
    truncated = _kernels_chosen(tmp_path, real[: len(real) // 4], digest)
    assert truncated[0] == 0 and "jit (" in truncated[1], truncated
    changed = bytearray(real)
    changed[len(changed) // 2] ^= 0xFF  # a foreign build: the right name, other code
    foreign = _kernels_chosen(tmp_path, bytes(changed), digest)
    assert foreign[0] == 0 and "jit (" in foreign[1] and "not the file" in foreign[1], foreign
    (tmp_path / "numba" / (path.name + ".blake2b")).unlink()
    unrecorded = _kernels_chosen(tmp_path, real, None)
    assert unrecorded[0] == 0 and "no recorded digest" in unrecorded[1], unrecorded
    intact = _kernels_chosen(tmp_path, real, digest)
    assert intact[0] == 0 and intact[1].startswith(f"compiled {tmp_path}"), intact


def test_numba_cache_dir_set_after_the_warm_up_still_finds_the_module(compiled, monkeypatch,
                                                                      tmp_path):  # fmt: skip
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "later"))
    _aot.module_path.cache_clear()
    _aot.kernels.cache_clear()
    try:
        assert _aot.kernels() is not _kernels
        assert _aot.kernels_in_use().startswith("compiled ")
    finally:
        _aot.module_path.cache_clear()
        _aot.kernels.cache_clear()


def test_the_module_name_follows_the_kernel_source(monkeypatch, tmp_path):
    """A changed kernel gets another file name: a stale module is never loaded."""
    if _aot.module_path() is None:
        pytest.skip("ahead-of-time kernels are built on Linux only")
    source = tmp_path / "_kernels.py"
    source.write_text(_aot._SOURCES[0].read_text() + "\n# changed\n")
    before = _aot.module_path()
    monkeypatch.setattr(_aot, "_SOURCES", (source, _aot._SOURCES[1]))
    _aot.module_path.cache_clear()
    try:
        assert _aot.module_path() != before
    finally:
        _aot.module_path.cache_clear()


def test_drawing_refuses_images_the_kernels_cannot_write():
    scene = demo_room(48, 36)
    result = render_view(scene, 1, "global", 30.0, 20.0, 64)
    with pytest.raises(draw.InvalidInputError, match="C-contiguous"):
        draw.draw_camera_glyphs(result.image[:, ::2], scene, result.camera)
    with pytest.raises(draw.InvalidInputError, match="uint8"):
        draw.draw_marker(result.image.astype(np.float32), "a", 10.0, 10.0)


def test_an_install_the_user_cannot_write_builds_into_the_user_cache(monkeypatch, tmp_path):
    if _aot.module_path() is None:
        pytest.skip("ahead-of-time kernels are built on Linux only")
    package = tmp_path / "site-packages" / "think3d"
    package.mkdir(parents=True)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setattr(_aot, "_PACKAGE", package)
    monkeypatch.setattr(_aot, "_writable", lambda folder: not str(folder).startswith(str(package)))
    _aot.module_path.cache_clear()
    try:
        path = _aot.module_path()
        assert path.parent == tmp_path / "cache" / "think3d" / "kernels"
        # A module that the install did build (say, as root) is found first.
        (package / "__pycache__").mkdir()
        (package / "__pycache__" / path.name).write_bytes(b"")
        _aot.module_path.cache_clear()
        assert _aot.module_path() == package / "__pycache__" / path.name
    finally:
        _aot.module_path.cache_clear()
