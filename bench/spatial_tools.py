"""Latency of the spatial tools' geometry on a 1M-point scene, against a render_view call of the
same scene in the same run (the tool the model already has; the ratio is tool / render).

Run: ``.venv/bin/python bench/spatial_tools.py``. One thread; medians of 9 runs after a warm-up.
Target (issue 20): each text tool under 10 ms, ``locate`` included.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

from _timing import median_ms  # noqa: E402
from render import room_with  # noqa: E402
from think3d import render_view  # noqa: E402
from think3d.spatial import Place, camera_pose, locate, measure, top_down_map  # noqa: E402
from think3d.threads import limit_threads  # noqa: E402


def main() -> None:
    limit_threads(1)
    scene = room_with(1_000_000)
    render_ms = median_ms(lambda: render_view(scene, 1, "global", 30.0, 20.0, 512))
    point = locate(scene, 1, x=500, y=600)
    cases = {
        "camera_pose": lambda: camera_pose(scene, 2, 1),
        "locate (pixel)": lambda: locate(scene, 1, x=500, y=600),
        "locate (box)": lambda: locate(scene, 1, box=(400, 500, 600, 700)),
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
    print(f"{'tool':>24} {'ms':>8} {'/ render':>9} {'< 10 ms':>8}")
    for name, call in cases.items():
        ms = median_ms(call)
        print(f"{name:>24} {ms:8.2f} {ms / render_ms:9.2f} {'yes' if ms < 10 else 'NO':>8}")


if __name__ == "__main__":
    main()
