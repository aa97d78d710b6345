"""Reconstruction: images → Scene, through a backend registry and a content-addressed cache.

Backends: ``pi3`` (our implementation of the Pi3 network, the paper's; CC BY-NC weights),
``da3`` (our Depth Anything 3, SMALL/BASE with Apache-2.0 weights, seconds on a CPU) and
``colmap`` (classical incremental SfM through pycolmap, CPU, no weights; sparse points). Each
imports its heavy dependencies only when created.
"""

from think3d.errors import MissingDependencyError
from think3d.recon.api import Reconstruction, reconstruct
from think3d.recon.base import (
    Progress,
    ReconstructionSettings,
    Reconstructor,
    available_backends,
    create_backend,
    register_backend,
)
from think3d.recon.cache import SceneCache, cache_key, default_cache_dir
from think3d.recon.preprocess import pi3_target_size


def _pi3(**options):  # lazy: importing think3d.recon must not import torch
    try:
        from think3d.recon.pi3.backend import Pi3Reconstructor
    except ImportError as exc:
        raise MissingDependencyError(
            f"the pi3 backend needs PyTorch ({exc.name} is missing): pip install 'think3d[recon]'"
        ) from exc
    return Pi3Reconstructor(**options)


def _da3(**options):
    try:
        from think3d.recon.da3.backend import DA3Reconstructor
    except ImportError as exc:
        raise MissingDependencyError(
            f"the da3 backend needs PyTorch and OpenCV ({exc.name} is missing): "
            "pip install 'think3d[recon]'"
        ) from exc
    return DA3Reconstructor(**options)


def _colmap(**options):
    from think3d.recon.colmap import ColmapReconstructor

    return ColmapReconstructor(**options)


register_backend("pi3", _pi3)
register_backend("da3", _da3)
register_backend("colmap", _colmap)

__all__ = [
    "Progress",
    "Reconstruction",
    "ReconstructionSettings",
    "Reconstructor",
    "SceneCache",
    "available_backends",
    "cache_key",
    "create_backend",
    "default_cache_dir",
    "pi3_target_size",
    "reconstruct",
    "register_backend",
]
