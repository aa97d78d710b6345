"""Reconstruction: images → Scene, through a backend registry and a content-addressed cache.

Backends: ``pi3`` (our implementation of the Pi3 network, the paper's; CC BY-NC weights),
``da3`` (our Depth Anything 3, SMALL/BASE with Apache-2.0 weights, seconds on a CPU) and
``colmap`` (classical incremental SfM through pycolmap, CPU, no weights; sparse points). Each
imports its heavy dependencies only when created.
"""

import importlib
from typing import TYPE_CHECKING, Any

from think3d.errors import MissingDependencyError
from think3d.recon.api import Reconstruction, reconstruct
from think3d.recon.base import (
    BackendOptions,
    BackendPool,
    Dtype,
    Progress,
    ReconstructionSettings,
    Reconstructor,
    available_backends,
    create_backend,
    default_backend,
    register_backend,
)
from think3d.recon.cache import SceneCache, cache_key, default_cache_dir
from think3d.recon.preprocess import pi3_target_size


def _torch_dtype(dtype: Dtype) -> Any:
    """``"fp32"``/``"bf16"`` as a torch dtype; ``None`` for ``"auto"`` (the backend decides)."""
    if dtype == "auto":
        return None
    import torch

    return {"fp32": torch.float32, "bf16": torch.bfloat16}[dtype]


def _pi3(options: BackendOptions) -> Reconstructor:
    # Lazy: importing think3d.recon must not import torch (`think3d --help` stays fast).
    try:
        from think3d.recon.pi3.backend import Pi3Reconstructor
    except ImportError as exc:
        raise MissingDependencyError(
            f"the pi3 backend needs PyTorch ({exc.name} is missing): pip install 'think3d[recon]'"
        ) from exc
    return Pi3Reconstructor(
        weights=options.weights,
        device=options.device,
        dtype=_torch_dtype(options.dtype),
        threads=options.threads,
    )


def _da3(options: BackendOptions) -> Reconstructor:
    try:
        from think3d.recon.da3.backend import DA3Reconstructor
    except ImportError as exc:
        raise MissingDependencyError(
            f"the da3 backend needs PyTorch and OpenCV ({exc.name} is missing): "
            "pip install 'think3d[recon]'"
        ) from exc
    return DA3Reconstructor(
        weights=options.weights,
        preset=options.preset,
        device=options.device,
        dtype=_torch_dtype(options.dtype),
        threads=options.threads,
    )


def _colmap(options: BackendOptions) -> Reconstructor:
    from think3d.recon.colmap import ColmapReconstructor

    return ColmapReconstructor(threads=options.threads or 1)


# The networks' loaders are public here too, but load lazily: they import PyTorch.
_LAZY = {"load_pi3": "think3d.recon.pi3.weights", "load_da3": "think3d.recon.da3.weights"}

if TYPE_CHECKING:
    from think3d.recon.da3.weights import load_da3
    from think3d.recon.pi3.weights import load_pi3


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        try:
            value = getattr(importlib.import_module(_LAZY[name]), name)
        except ImportError as exc:
            raise MissingDependencyError(
                f"{name} needs PyTorch ({exc.name} is missing): pip install 'think3d[recon]'"
            ) from exc
        globals()[name] = value
        return value
    from think3d._deprecation import moved_attribute

    return moved_attribute(__name__, name)  # load_images, sample_video_frames: moved


register_backend("pi3", _pi3)
register_backend("da3", _da3)
register_backend("colmap", _colmap)

__all__ = [
    "BackendOptions",
    "BackendPool",
    "Dtype",
    "Progress",
    "Reconstruction",
    "ReconstructionSettings",
    "Reconstructor",
    "SceneCache",
    "available_backends",
    "cache_key",
    "create_backend",
    "default_backend",
    "default_cache_dir",
    "load_da3",
    "load_pi3",
    "pi3_target_size",
    "reconstruct",
    "register_backend",
]
