"""Cache-hit cost of reconstruct(): key computation plus loading a 1M-point scene.

Run: ``.venv/bin/python bench/recon_cache.py``. The baseline, measured in the same run, is
decoding the 8 input images themselves (672x378 PNGs), the work every call does anyway.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from _timing import median_ms  # noqa: E402
from think3d.images import load_images  # noqa: E402
from think3d.recon import ReconstructionSettings, SceneCache, cache_key, reconstruct  # noqa: E402
from think3d.synthetic import demo_room  # noqa: E402


class StoredBackend:
    """Returns a prepared scene; only its cache entry matters here."""

    name = "bench"
    weights_id = "bench-v1"

    def __init__(self, scene) -> None:
        self.scene = scene

    def reconstruct(self, images, settings, progress=None):
        return self.scene


def main() -> None:
    scene = demo_room(620, 465)  # about 1M points
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as folder:
        paths = []
        for k in range(8):
            path = Path(folder) / f"image_{k}.png"
            Image.fromarray(rng.integers(0, 255, (378, 672, 3), dtype=np.uint8)).save(path)
            paths.append(path)
        cache = SceneCache(Path(folder) / "cache")
        backend = StoredBackend(scene)
        reconstruct(paths, backend, cache=cache)  # the miss fills the entry
        hit = median_ms(lambda: reconstruct(paths, backend, cache=cache))
        decode = median_ms(lambda: load_images(paths))
        arrays = load_images(paths)
        key = median_ms(
            lambda: cache_key(arrays, "bench", "bench-v1", ReconstructionSettings().to_json())
        )
    print(f"scene: {scene.num_points:,} points, 8 input images of 672x378")
    print(f"cache hit, whole reconstruct() call: {hit:7.1f} ms")
    print(f"  of which decoding the 8 images:    {decode:7.1f} ms (baseline)")
    print(f"  of which hashing them (cache key): {key:7.1f} ms")
    print(
        f"hit cost beyond decoding the inputs: {hit - decode:7.1f} ms "
        f"({hit / decode:.2f}x the decode alone)"
    )


if __name__ == "__main__":
    main()
