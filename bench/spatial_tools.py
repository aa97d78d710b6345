"""Latency of the spatial tools on a 1M-point scene, against a render_view call of the same
scene in the same run (the tool the model already has; the ratio is tool / render), and the
renderer's first pass (which ``locate`` runs on a pixel window) against its earlier kernel
(``_kernels_before``), also in the same run, with identical output checked.

Run: ``.venv/bin/python bench/spatial_tools.py``. One thread; medians of 9 runs after a warm-up.
Target (issue 20): each text tool under 10 ms, ``locate`` included.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import functools  # noqa: E402

import numpy as np  # noqa: E402

from _kernels_before import zbuffer_centers_before  # noqa: E402
from _timing import median_ms  # noqa: E402
from render import room_with  # noqa: E402
from think3d import _kernels, render_view  # noqa: E402
from think3d.agent.toolset import PointBook, ToolSet  # noqa: E402
from think3d.scene import Camera, Scene  # noqa: E402
from think3d.spatial import Place, camera_pose, locate, measure, top_down_map  # noqa: E402
from think3d.threads import limit_threads  # noqa: E402


def first_pass(kernel, scene: Scene, camera: Camera, rows: tuple[int, int],
               columns: tuple[int, int]) -> np.ndarray:  # fmt: skip
    """``render.index_window``'s keys, with ``kernel`` as the first pass."""
    (top, bottom), (left, right) = rows, columns
    w2c = camera.R.T
    params = np.concatenate(
        [w2c.ravel(), -w2c @ camera.t,
         [camera.K[0, 0], camera.K[1, 1], camera.K[0, 2] - left, camera.K[1, 2] - top, 1e-6]]
    ).astype(np.float32)  # fmt: skip
    xs, ys, zs = scene.points_by_axis
    if kernel is zbuffer_centers_before:  # keys with a scratch slot past the window
        keys = np.full((bottom - top) * (right - left) + 1, _kernels.EMPTY_KEY, dtype=np.int64)
        kernel(xs, ys, zs, params, right - left, bottom - top, keys)
        return keys[:-1]
    keys = np.full((bottom - top) * (right - left), _kernels.EMPTY_KEY, dtype=np.int64)
    kernel(xs, ys, zs, params, right - left, bottom - top, 0, keys)
    return keys


def main() -> None:
    limit_threads(1)
    scene = room_with(1_000_000)
    render_ms = median_ms(lambda: render_view(scene, 1, "global", 30.0, 20.0, 512))
    point = locate(scene, 1, x=500, y=600)
    tools = ToolSet.parse("spatial")
    cases = {
        "camera_pose": lambda: camera_pose(scene, 2, 1),
        "locate (pixel)": lambda: locate(scene, 1, x=500, y=600),
        "locate (box)": lambda: locate(scene, 1, box=(400, 500, 600, 700)),
        "locate (box), tool call": lambda: tools.execute(
            scene,
            tools.validate("locate", '{"camera": 1, "box": [400, 500, 600, 700]}', 4),
            PointBook(),
            render_number=1,
        ),
        "measure (facing)": lambda: measure(
            scene, Place.of_camera(scene, 1), Place.of_point(point), Place.of_camera(scene, 2)
        ),
        "top_down_map (a render)": lambda: top_down_map(scene, (Place.of_point(point),), size=512),
    }
    first = scene.camera(1)
    print(
        f"scene: {scene.num_points:,} points, cameras {first.width}x{first.height}; "
        f"render_view 512 px: {render_ms:.2f} ms (baseline)"
    )
    print(f"{'tool':>26} {'ms':>8} {'/ render':>9} {'< 10 ms':>8}")
    for name, call in cases.items():
        ms = median_ms(call)
        text = "yes" if ms < 10 else "NO" if "render" not in name else "-"
        print(f"{name:>26} {ms:8.2f} {ms / render_ms:9.2f} {text:>8}")
    print("\nthe renderer's first pass (nearest point per pixel centre), this kernel / before:")
    for name, rows, columns in (
        ("locate's pixel window", (300, 301), (300, 301)),
        ("locate's box window", (300, 349), (300, 366)),
        ("a whole input image", (0, first.height), (0, first.width)),
    ):
        now = first_pass(_kernels.zbuffer_centers, scene, first, rows, columns)
        before = first_pass(zbuffer_centers_before, scene, first, rows, columns)
        assert np.array_equal(now, before), "the kernels disagree"
        now_ms, before_ms = (
            median_ms(functools.partial(first_pass, kernel, scene, first, rows, columns))
            for kernel in (_kernels.zbuffer_centers, zbuffer_centers_before)
        )
        print(f"{name:>26} {now_ms:8.2f} ms  before {before_ms:8.2f} ms  ratio "
              f"{now_ms / before_ms:5.2f}  (identical keys)")  # fmt: skip


if __name__ == "__main__":
    main()
