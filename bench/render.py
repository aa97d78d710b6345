"""Renderer benchmark: think3d's splatting against its own kernels as they were when issue 23
was filed (``bench/_kernels_before.py``) and against a vectorised NumPy z-buffer.

Run: ``bash dev.sh bench`` or ``.venv/bin/python bench/render.py [--quick] [--threads 2]``.

Scenes are the demo room's surfaces (ray-cast, so the depth structure is a real room's),
subsampled to N points. Every case is timed as the median of ≥ 7 runs after a warm-up, and
every baseline runs in the same process on the same points, interleaved with ours. The kernel
pipeline of ``render._render`` and the earlier one must give identical images, depth and
index (asserted). ``--threads 2`` adds the parallel first pass against one thread. The last
section starts fresh processes to measure the start-up with the numba cache warm and cold.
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
import time  # noqa: E402

import numpy as np  # noqa: E402

from _kernels_before import render_before23  # noqa: E402
from _timing import median_ms  # noqa: E402
from think3d import RenderOptions, Scene, encode_image, render_view  # noqa: E402
from think3d._raster import _first_pass_params, _shares  # noqa: E402
from think3d.geometry import make_view  # noqa: E402
from think3d.render import _render  # noqa: E402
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


START_UP = """
import numpy, sys, time
t0 = time.perf_counter()
from think3d import render_view
from think3d.synthetic import demo_room
t1 = time.perf_counter()
scene = demo_room(64, 48)
t2 = time.perf_counter()
render_view(scene, 1, sys.argv[1], 30, 20, 256)
t3 = time.perf_counter()
print(t1 - t0, t3 - t2, "numba" in sys.modules)
"""


def start_up(kernels: str, mode: str) -> tuple[float, float, bool]:
    """A fresh process with NumPy imported: seconds to import think3d, seconds of its first
    ``mode`` frame, whether numba was imported. ``kernels``: "compiled" (the ahead-of-time
    module, as installed), "jit" (numba's cache warm) or "jit-cold" (an empty numba cache)."""
    env = dict(os.environ)
    runs = []
    with tempfile.TemporaryDirectory() as cache:
        if kernels != "compiled":
            env["THINK3D_KERNELS"] = "jit"
        if kernels == "jit-cold":
            env["NUMBA_CACHE_DIR"] = cache
        for _ in range(1 if kernels == "jit-cold" else 5):
            output = subprocess.run(
                [sys.executable, "-c", START_UP, mode], env=env, capture_output=True, text=True,
                check=True,
            ).stdout.split()  # fmt: skip
            runs.append((float(output[0]), float(output[1]), output[2] == "True"))
    return min(runs, key=lambda run: run[0] + run[1])


def help_seconds() -> float:
    """Wall time of ``think3d --help`` in a fresh process (best of 5)."""
    times = []
    for _ in range(5):
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "think3d", "--help"], capture_output=True, check=True)
        times.append(time.perf_counter() - started)
    return min(times)


def kernel_pipeline(scene: Scene, camera: Camera, splat: int, near: float) -> tuple:
    """Ours and the earlier pipeline on the same view: two callables returning
    ``(image, depth, index)``."""
    options = RenderOptions(splat=splat)
    params = _first_pass_params(camera, near)

    def ours() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        result = _render(scene.points_by_axis, scene.packed_colors, camera, options, near, 0.0)
        return result.image, result.depth, result.index

    def before() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return render_before23(
            scene.points_by_axis, scene.colors, params, camera.width, camera.height, splat
        )

    return ours, before


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the 4M-point cases")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument(
        "--threads", type=int, default=1, help="also time the parallel first pass on N threads"
    )
    args = parser.parse_args()
    limit_threads(1)
    sizes = [200_000, 1_000_000] + ([] if args.quick else [4_000_000])
    print(
        f"think3d renderer benchmark (median of {args.repeats} runs after warm-up; 1 thread "
        "unless said)\n"
        "  view: render_view, global + glyphs (make_view, kernels, glyph overlay)\n"
        "  kernels: render._render now / the same at bbcb95f (bench/_kernels_before.py), "
        "identical output\n"
    )
    header = (
        f"{'points':>9} {'size':>9} {'splat':>5} {'view ms':>8} {'kernels':>8} "
        f"{'before':>7} {'ratio':>6} {'numpy ms':>9}"
        + (f" {f'{args.threads} thr':>7} {'speed-up':>8}" if args.threads > 1 else "")
    )
    print(header)
    print("-" * len(header))
    one_by_one = 0.0
    for n in sizes:
        scene = room_with(n)
        cases = [(512, 1), (512, 3)] + ([(1024, 3)] if n == 1_000_000 else [])
        for size, splat in cases:
            square = (size, size)
            options = RenderOptions(splat=splat)
            view_ms = median_ms(
                functools.partial(
                    render_view, scene, 2, "global", 45, 30, square, render_options=options,
                    glyphs=True,
                ),
                args.repeats,
            )  # fmt: skip
            view = make_view(scene, 2, "global", 45, 30, square)
            near = view.near or 1e-3 * scene.radius
            ours, before = kernel_pipeline(scene, view.camera, splat, near)
            for mine, theirs in zip(ours(), before(), strict=True):
                assert np.array_equal(mine, theirs), "the pipelines disagree"
            ours_ms, before_ms = (median_ms(f, args.repeats) for f in (ours, before))
            if n == 1_000_000 and size == 512 and splat == 1:
                one_by_one = view_ms
            numpy_ms = (
                median_ms(
                    functools.partial(
                        numpy_zbuffer, scene.points, scene.colors, view.camera, splat, near
                    ),
                    3,
                )
                if n <= 1_000_000
                else float("nan")
            )
            line = (
                f"{n:>9,} {size:>4}x{size:<4} {splat}x{splat:<3} {view_ms:>8.2f} {ours_ms:>8.2f} "
                f"{before_ms:>7.2f} {ours_ms / before_ms:>6.2f} {numpy_ms:>9.1f}"
            )
            if args.threads > 1:
                limit_threads(args.threads)
                for mine, theirs in zip(ours(), before(), strict=True):
                    assert np.array_equal(mine, theirs), "the parallel pass disagrees"
                parallel_ms = median_ms(ours, args.repeats)
                limit_threads(1)
                shares = _shares(n, args.threads)
                line += f" {parallel_ms:>7.2f} {ours_ms / parallel_ms:>7.2f}x" + (
                    "  (1 share: the serial path)" if shares == 1 else ""
                )
            print(line)
            if n == 1_000_000 and size == 512 and splat == 3 and one_by_one:
                within = "yes" if view_ms <= 1.5 * one_by_one else "NO"
                print(
                    f"{'':>9} targets: 1x1 view {one_by_one:.2f} ms (<= 4 ms: "
                    f"{'yes' if one_by_one <= 4 else 'NO'}), 3x3 / 1x1 = "
                    f"{view_ms / one_by_one:.2f} (<= 1.5: {within})"
                )
    image = render_view(room_with(1_000_000), 2, "global", 45, 30, (512, 512)).image
    print("\nencoding a 512x512 render for a model:")
    for fmt in ("jpeg", "png"):
        ms = median_ms(functools.partial(encode_image, image, fmt), args.repeats)
        print(f"  {fmt:<5} {ms:6.2f} ms  ({len(encode_image(image, fmt)) / 1024:.0f} KiB)")
    print(
        "\nstart-up: a fresh process with NumPy imported, `from think3d import render_view`, "
        "then its first frame (64x48-px demo room, 256 px; best of 5)"
    )
    print(f"{'kernels':>10} {'view':>7} {'import ms':>9} {'1st frame':>9} {'total':>7} "
          f"{'/ jit':>6} {'numba':>6}")  # fmt: skip
    for mode in ("global", "ego"):
        jit = start_up("jit", mode)
        for kind in ("compiled", "jit", "jit-cold"):
            imported, first, numba = jit if kind == "jit" else start_up(kind, mode)
            total = imported + first
            print(
                f"{kind:>10} {mode:>7} {imported * 1e3:>9.0f} {first * 1e3:>9.0f} "
                f"{total * 1e3:>7.0f} {total / sum(jit[:2]):>6.2f} {'yes' if numba else 'no':>6}"
            )
    print(f"\n`think3d --help`: {help_seconds():.2f} s (target < 0.3 s)")


if __name__ == "__main__":
    main()
