"""The reconstruction protocol, its settings and the backend registry.

A backend turns RGB images into a :class:`~think3d.scene.Scene`. Adding one (VGGT, Pi3X,
Depth-Anything-3, ...) means writing a class with ``name``, ``weights_id`` and
``reconstruct(images, settings, progress)`` and registering a factory under a name; the cache,
the CLI and every consumer then work with it unchanged.
"""

from __future__ import annotations

import dataclasses
import os
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from think3d.errors import InvalidInputError
from think3d.scene import Scene

__all__ = [
    "DTYPES",
    "STAGES",
    "BackendOptions",
    "BackendPool",
    "Dtype",
    "Preset",
    "Progress",
    "ReconstructionSettings",
    "Reconstructor",
    "available_backends",
    "create_backend",
    "default_backend",
    "register_backend",
]

STAGES = ("load", "preprocess", "forward", "filter")
"""The stages a backend reports, in order (a backend may skip some)."""

Progress = Callable[[str], None]
"""Called with the name of each stage (one of :data:`STAGES`) as it starts."""


@dataclass(frozen=True)
class ReconstructionSettings:
    """Settings shared by the backends; part of the cache key.

    Args:
        conf_threshold: keep pixels whose confidence (sigmoid of the logits) exceeds this.
        edge_rtol: drop pixels on depth edges (3x3 depth spread above this share of the
            depth); ``None`` keeps them.
        max_points: cap on the points kept, taken evenly (deterministic).
    """

    conf_threshold: float = 0.1
    edge_rtol: float | None = 0.03
    max_points: int = 1_000_000

    def __post_init__(self) -> None:
        if not 0 <= self.conf_threshold < 1:
            raise InvalidInputError(f"conf_threshold: must be in [0, 1), got {self.conf_threshold}")
        if self.edge_rtol is not None and not self.edge_rtol > 0:
            raise InvalidInputError(f"edge_rtol: must be > 0 or None, got {self.edge_rtol}")
        if self.max_points < 1:
            raise InvalidInputError(f"max_points: must be ≥ 1, got {self.max_points}")

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@runtime_checkable
class Reconstructor(Protocol):
    """What every backend provides."""

    @property
    def name(self) -> str:
        """Registry name, e.g. ``"pi3"``."""
        ...

    @property
    def weights_id(self) -> str:
        """Identifies the weights (or the algorithm version) for the cache key, cheaply."""
        ...

    def reconstruct(
        self,
        images: Sequence[np.ndarray],
        settings: ReconstructionSettings,
        progress: Progress | None = None,
    ) -> Scene:
        """Reconstruct ``(H, W, 3)`` uint8 RGB images (any sizes) into one scene."""
        ...


Dtype = Literal["auto", "fp32", "bf16"]
Preset = Literal["small", "base"]
"""The released Depth Anything 3 checkpoints with Apache-2.0 weights."""
DTYPES: tuple[Dtype, ...] = ("auto", "fp32", "bf16")


def default_backend() -> str:
    """The backend every front door uses unless told otherwise: ``$THINK3D_BACKEND``, else
    ``"pi3"``, the paper's reconstructor (``THINK3D_BACKEND=da3`` makes the Apache-2.0,
    CPU-sized Depth Anything 3 the default)."""
    return os.environ.get("THINK3D_BACKEND") or "pi3"


@dataclass(frozen=True)
class BackendOptions:
    """Which backend to build and how; every factory reads the fields it understands.

    Args:
        name: a registered backend (:func:`available_backends`); default
            :func:`default_backend`, read when the options are made.
        preset: ``da3``: ``"small"`` (34 M parameters) or ``"base"`` (135 M).
        weights: a checkpoint path (``pi3``, ``da3``); ``None``: the backend's environment
            variable, then the hub cache.
        device: ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda:1"``, ...
        dtype: ``"auto"`` (the backend's default), ``"fp32"`` or ``"bf16"``.
        threads: CPU threads for the forward pass (``None``: leave the library's setting).
    """

    name: str = field(default_factory=default_backend)
    preset: Preset = "small"
    weights: Path | None = None
    device: str = "auto"
    dtype: Dtype = "auto"
    threads: int | None = None

    def __post_init__(self) -> None:
        if self.dtype not in DTYPES:
            raise InvalidInputError(f"dtype: {self.dtype!r}; use one of {', '.join(DTYPES)}")
        if self.weights is not None and not isinstance(self.weights, Path):
            object.__setattr__(self, "weights", Path(self.weights))


_REGISTRY: dict[str, Callable[[BackendOptions], Reconstructor]] = {}


def register_backend(name: str, factory: Callable[[BackendOptions], Reconstructor]) -> None:
    """Make ``create_backend(BackendOptions(name, ...))`` call ``factory(options)``."""
    _REGISTRY[name] = factory


def available_backends() -> list[str]:
    return sorted(_REGISTRY)


def create_backend(options: BackendOptions | str | None = None, **legacy: Any) -> Reconstructor:
    """Build a registered backend (``None``: the default one); unknown names list the known
    ones. Building is cheap: networks load on the first reconstruction.

    ``create_backend("da3", device="cpu")`` (a name and keywords) is the deprecated form of
    ``create_backend(BackendOptions(name="da3", device="cpu"))`` (removed in 0.3.0)."""
    if isinstance(options, str) or legacy:
        from think3d._deprecation import warn_renamed

        warn_renamed("create_backend(name, **options)", "create_backend(BackendOptions(...))")
        fields = {f.name for f in dataclasses.fields(BackendOptions)} - {"name"}
        unknown = sorted(set(legacy) - fields)
        if unknown or (options is not None and not isinstance(options, str)):
            raise InvalidInputError(
                f"create_backend: unknown option(s) {', '.join(unknown) or 'with BackendOptions'}"
                f"; pass BackendOptions({', '.join(sorted(fields))}, name=...)"
            )
        options = BackendOptions(name=options or default_backend(), **legacy)
    options = options or BackendOptions()
    if options.name not in _REGISTRY:
        raise InvalidInputError(
            f"backend: {options.name!r} is unknown; available: {', '.join(available_backends())}"
        )
    return _REGISTRY[options.name](options)


class BackendPool:
    """Backends built once per :class:`BackendOptions` and kept, with their loaded networks,
    for the life of a server (building is cheap, but the first reconstruction of each new
    backend object loads its network: seconds for DA3, a minute for Pi3 on a CPU)."""

    def __init__(self) -> None:
        self._backends: dict[BackendOptions, Reconstructor] = {}
        self._lock = threading.Lock()

    def get(self, options: BackendOptions) -> Reconstructor:
        with self._lock:
            if options not in self._backends:
                self._backends[options] = create_backend(options)
            return self._backends[options]
