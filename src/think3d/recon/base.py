"""The reconstruction protocol, its settings and the backend registry.

A backend turns RGB images into a :class:`~think3d.scene.Scene`. Adding one (VGGT, Pi3X,
Depth-Anything-3, ...) means writing a class with ``name``, ``weights_id`` and
``reconstruct(images, settings, progress)`` and registering a factory under a name; the cache,
the CLI and every consumer then work with it unchanged.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from think3d.errors import InvalidInputError
from think3d.scene import Scene

__all__ = [
    "STAGES",
    "Progress",
    "ReconstructionSettings",
    "Reconstructor",
    "available_backends",
    "create_backend",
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


_REGISTRY: dict[str, Callable[..., Reconstructor]] = {}


def register_backend(name: str, factory: Callable[..., Reconstructor]) -> None:
    """Make ``create_backend(name, **options)`` call ``factory(**options)``."""
    _REGISTRY[name] = factory


def available_backends() -> list[str]:
    return sorted(_REGISTRY)


def create_backend(name: str, **options: Any) -> Reconstructor:
    """Build a registered backend; unknown names list the known ones."""
    if name not in _REGISTRY:
        raise InvalidInputError(
            f"backend: {name!r} is unknown; available: {', '.join(available_backends())}"
        )
    return _REGISTRY[name](**options)
