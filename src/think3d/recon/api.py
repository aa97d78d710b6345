"""``reconstruct``: images in, a cached Scene out, whatever the backend."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from think3d.images import ImageInput, load_images
from think3d.recon.base import Progress, ReconstructionSettings, Reconstructor, create_backend
from think3d.recon.cache import SceneCache, image_digest, key_of_digests
from think3d.scene import Scene

__all__ = ["Reconstruction", "reconstruct", "reconstruction_key"]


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
    backend: Reconstructor | None = None,
    *,
    settings: ReconstructionSettings | None = None,
    cache: SceneCache | bool | None = True,
    progress: Progress | None = None,
) -> Reconstruction:
    """Reconstruct images into a scene, reading and filling the content-addressed cache.

    Args:
        images: paths, PIL images or RGB arrays (1 or more, any sizes).
        backend: a :class:`Reconstructor` (``create_backend(BackendOptions("da3"))``);
            ``None``: the default backend (:func:`~think3d.recon.default_backend`).
        settings: filtering and capping; part of the cache key.
        cache: ``True`` for the default cache directory, a :class:`SceneCache`, or
            ``False``/``None`` to skip the cache.
        progress: called with each stage's name.

    The scene's ``source`` records what made it (backend, weights, settings and each input
    image's digest), written here once for every backend; a backend adds only what it alone
    knows (e.g. its network's input size).
    """
    settings = settings or ReconstructionSettings()
    seconds: dict[str, float] = {}
    started = time.perf_counter()
    arrays = load_images(images)
    seconds["load images"] = time.perf_counter() - started
    reconstructor = backend if backend is not None else create_backend()
    digests = [image_digest(image) for image in arrays]  # hashed once: the key and the source
    key = _key(digests, reconstructor, settings)
    store = SceneCache() if cache is True else (cache or None)
    if store is not None:
        started = time.perf_counter()
        cached = store.get(key)
        seconds["cache"] = time.perf_counter() - started
        if cached is not None:
            return Reconstruction(scene=cached, cache_hit=True, key=key, seconds=seconds)
    started = time.perf_counter()
    made = reconstructor.reconstruct(arrays, settings, progress)
    seconds["reconstruct"] = time.perf_counter() - started
    scene = made.with_source(
        {
            "backend": reconstructor.name,
            "weights": reconstructor.weights_id,
            "settings": settings.to_json(),
            **made.source,
            "images": digests,
        }
    )
    if store is not None:
        scene = store.put(key, scene)
    return Reconstruction(scene=scene, cache_hit=False, key=key, seconds=seconds)


def reconstruction_key(
    images: Sequence[ImageInput],
    backend: Reconstructor,
    settings: ReconstructionSettings | None = None,
) -> str:
    """The cache key :func:`reconstruct` reads and fills for ``images`` made by ``backend``
    with ``settings``, without reconstructing (a data set that names each row's scene,
    ``SceneCache().path(key)``, before every shard has reconstructed it)."""
    digests = [image_digest(image) for image in load_images(images)]
    return _key(digests, backend, settings or ReconstructionSettings())


def _key(digests: Sequence[str], backend: Reconstructor, settings: ReconstructionSettings) -> str:
    """The one cache key of a reconstruction (images, backend, its weights, the settings)."""
    return key_of_digests(digests, backend.name, backend.weights_id, settings.to_json())
