"""Renderer benchmark: think3d's numba splatting against a vectorised NumPy z-buffer.

Run: ``bash dev.sh bench`` or ``.venv/bin/python bench/render.py [--quick]``.

Scenes are the demo room's surfaces (ray-cast, so the depth structure is a real room's),
subsampled to N points. Every case is timed as the median of ≥ 7 runs after a warm-up, on one
thread, and the NumPy baseline runs in the same process on the same points. The last section
starts fresh processes to measure the JIT start-up with the numba cache warm and cold.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import functools  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402

import numpy as np  # noqa: E402

from _timing import median_ms  # noqa: E402
from think3d import RenderOptions, Scene, encode_image, render_view  # noqa: E402
from think3d.geometry import make_view  # noqa: E402
from think3d.scene import Camera  # noqa: E402
from think3d.synthetic import demo_room  # noqa: E402
from think3d.threads import limit_threads  # noqa: E402


def room_with(n: int) -> Scene:
    """The demo room with exactly ``n`` points (ray-cast densely enough, then subsampled)."""
    scale = np.sqrt(n / (0.85 * 4 * 320 * 240)) * 1.05
    room = demo_room(int(320 * scale), int(240 * scale))
    keep = np.random.default_rng(0).choice(room.num_points, size=n, replace=room.num_points < n)
    keep.sort()
    return Scene(
        points=room.points[keep], colors=room.colors[keep], cameras=room.cameras, source=room.source
    )


def numpy_zbuffer(
    points: np.ndarray, colors: np.ndarray, camera: Camera, splat: int, near: float
) -> np.ndarray:
    """The usual vectorised renderer: project, cull, sort far-to-near, scatter (last wins)."""
    points_cam = (points - camera.t.astype(np.float32)) @ camera.R.astype(np.float32)
    z = points_cam[:, 2]
    keep = z > near
    points_cam, z, shown = points_cam[keep], z[keep], colors[keep]
    u = np.floor(camera.K[0, 0] * points_cam[:, 0] / z + camera.K[0, 2] + 0.5).astype(np.int64)
    v = np.floor(camera.K[1, 1] * points_cam[:, 1] / z + camera.K[1, 2] + 0.5).astype(np.int64)
    order = np.argsort(-z, kind="stable")
    u, v, shown = u[order], v[order], shown[order]
    image = np.zeros((camera.height * camera.width, 3), dtype=np.uint8)
    half = splat // 2
    for dy in range(-half, splat - half):
        for dx in range(-half, splat - half):
            uu, vv = u + dx, v + dy
            inside = (uu >= 0) & (uu < camera.width) & (vv >= 0) & (vv < camera.height)
            image[(vv * camera.width + uu)[inside]] = shown[inside]
    return image.reshape(camera.height, camera.width, 3)


def jit_start_up(cold: bool) -> float:
    """Seconds for the first render in a fresh process (numba cache warm or empty)."""
    code = (
        "import time; t=time.perf_counter();"
        "from think3d.synthetic import demo_room; from think3d import render_view;"
        "s=demo_room(64, 48); t0=time.perf_counter(); render_view(s, 1, 'global', 30, 20, 256);"
        "print(time.perf_counter()-t0)"
    )
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as cache:
        if cold:
            env["NUMBA_CACHE_DIR"] = cache
        output = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        ).stdout
    return float(output.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the 4M-point cases")
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    limit_threads(1)
    sizes = [200_000, 1_000_000] + ([] if args.quick else [4_000_000])
    print(
        "think3d renderer benchmark (1 thread; median of "
        f"{args.repeats} runs after warm-up; baseline: vectorised NumPy z-buffer)\n"
    )
    header = (
        f"{'points':>9} {'size':>9} {'splat':>5} {'view':<16} {'think3d ms':>10} "
        f"{'numpy ms':>9} {'speed-up':>8}"
    )
    print(header)
    print("-" * len(header))
    for n in sizes:
        scene = room_with(n)
        cases = [(512, 1), (512, 3)] + ([(1024, 3)] if n == 1_000_000 else [])
        for size, splat in cases:
            options = RenderOptions(splat=splat)
            for label, mode, glyphs in (("global + glyphs", "global", True), ("ego", "ego", False)):
                square = (size, size)
                ours = median_ms(
                    functools.partial(
                        render_view,
                        scene,
                        2,
                        mode,
                        45,
                        30,
                        square,
                        render_options=options,
                        glyphs=glyphs,
                    ),
                    args.repeats,
                )
                view = make_view(scene, 2, mode, 45, 30, square)
                near = view.near or 1e-3 * scene.radius
                baseline = median_ms(
                    functools.partial(
                        numpy_zbuffer, scene.points, scene.colors, view.camera, splat, near
                    ),
                    max(3, args.repeats // 3),
                )
                print(
                    f"{n:>9,} {size:>4}x{size:<4} {splat}x{splat:<3} {label:<16} "
                    f"{ours:>10.2f} {baseline:>9.1f} {baseline / ours:>7.0f}x"
                )
    image = render_view(room_with(1_000_000), 2, "global", 45, 30, (512, 512)).image
    print("\nencoding a 512x512 render for a model:")
    for fmt in ("jpeg", "png"):
        ms = median_ms(functools.partial(encode_image, image, fmt), args.repeats)
        print(f"  {fmt:<5} {ms:6.2f} ms  ({len(encode_image(image, fmt)) / 1024:.0f} KiB)")
    print("\nJIT start-up, first render in a fresh process:")
    print(f"  numba cache warm: {jit_start_up(cold=False):6.2f} s")
    print(f"  numba cache cold: {jit_start_up(cold=True):6.2f} s")


if __name__ == "__main__":
    main()
