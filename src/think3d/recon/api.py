"""``reconstruct``: images in, a cached Scene out, whatever the backend."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from think3d.images import ImageInput, load_images
from think3d.recon.base import Progress, ReconstructionSettings, Reconstructor, create_backend
from think3d.recon.cache import SceneCache, cache_key
from think3d.scene import Scene

__all__ = ["Reconstruction", "reconstruct"]


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """A reconstructed scene and how it was obtained.

    Args:
        scene: the scene (camera k is input image k).
        cache_hit: it came from the cache.
        key: its cache key.
        seconds: wall time per stage ("load images", "cache", "reconstruct").
    """

    scene: Scene
    cache_hit: bool
    key: str
    seconds: dict[str, float] = field(default_factory=dict)


def reconstruct(
    images: Sequence[ImageInput],
    backend: Reconstructor | str = "pi3",
    *,
    settings: ReconstructionSettings | None = None,
    cache: SceneCache | bool | None = True,
    progress: Progress | None = None,
) -> Reconstruction:
    """Reconstruct images into a scene, reading and filling the content-addressed cache.

    Args:
        images: paths, PIL images or RGB arrays (1 or more, any sizes).
        backend: a :class:`Reconstructor` or a registered name (``"pi3"``, ``"colmap"``).
        settings: filtering and capping; part of the cache key.
        cache: ``True`` for the default cache directory, a :class:`SceneCache`, or
            ``False``/``None`` to skip the cache.
        progress: called with each stage's name.
    """
    settings = settings or ReconstructionSettings()
    seconds: dict[str, float] = {}
    started = time.perf_counter()
    arrays = load_images(images)
    seconds["load images"] = time.perf_counter() - started
    reconstructor = create_backend(backend) if isinstance(backend, str) else backend
    store = SceneCache() if cache is True else (cache or None)
    key = cache_key(arrays, reconstructor.name, reconstructor.weights_id, settings.to_json())
    if store is not None:
        started = time.perf_counter()
        cached = store.get(key)
        seconds["cache"] = time.perf_counter() - started
        if cached is not None:
            return Reconstruction(scene=cached, cache_hit=True, key=key, seconds=seconds)
    started = time.perf_counter()
    scene = reconstructor.reconstruct(arrays, settings, progress)
    seconds["reconstruct"] = time.perf_counter() - started
    if store is not None:
        scene = store.put(key, scene)
    return Reconstruction(scene=scene, cache_hit=False, key=key, seconds=seconds)
