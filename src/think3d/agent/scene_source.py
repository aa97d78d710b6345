"""Where the agent's scene comes from: reconstructed lazily on the first render (at most
once per question, through the cache), given up front, or none (a policy that never renders)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from think3d.images import ImageInput
from think3d.recon.base import ReconstructionSettings, Reconstructor
from think3d.recon.cache import SceneCache
from think3d.scene import Scene

__all__ = ["LoadedScene", "SceneSource"]


@dataclass(frozen=True, eq=False)
class LoadedScene:
    scene: Scene
    seconds: float
    reconstructed_now: bool
    info: dict[str, Any] = field(default_factory=dict)


class SceneSource:
    """A scene for one task.

    Use :meth:`fixed` for a precomputed scene (``think3d ask --scene``, RL over cached point
    clouds), :meth:`lazy` to reconstruct the task's images on first use, or :meth:`none` for
    an episode that never renders (``Think3DAgent.scene_for`` picks).
    """

    def __init__(
        self,
        scene: Scene | None = None,
        images: Sequence[ImageInput] = (),
        backend: Reconstructor | None = None,
        settings: ReconstructionSettings | None = None,
        cache: SceneCache | bool | None = True,
    ) -> None:
        self._scene = scene
        self._images = list(images)
        self._backend = backend
        self._settings = settings
        self._cache = cache
        self._reported = False

    @classmethod
    def fixed(cls, scene: Scene) -> SceneSource:
        return cls(scene=scene)

    @classmethod
    def lazy(
        cls,
        images: Sequence[ImageInput],
        backend: Reconstructor,
        *,
        settings: ReconstructionSettings | None = None,
        cache: SceneCache | bool | None = True,
    ) -> SceneSource:
        return cls(images=images, backend=backend, settings=settings, cache=cache)

    @classmethod
    def none(cls) -> SceneSource:
        """No scene: :meth:`get` is a bug (the agent asks only when its policy renders)."""
        return cls()

    @property
    def loaded(self) -> bool:
        return self._scene is not None

    def get(self) -> LoadedScene:
        """The scene; the first call of a lazy source reconstructs (or reads the cache)."""
        if self._scene is not None:
            first = not self._reported
            self._reported = True
            return LoadedScene(
                self._scene,
                0.0,
                reconstructed_now=first,
                info={
                    "backend": self._scene.source.get("backend"),
                    "precomputed": True,
                    "points": self._scene.num_points,
                },
            )
        if self._backend is None:
            raise RuntimeError("SceneSource.none() has no scene: this policy was not to render")
        from think3d.recon.api import reconstruct

        started = time.perf_counter()
        result = reconstruct(
            self._images, self._backend, settings=self._settings, cache=self._cache
        )
        self._scene = result.scene
        self._reported = True
        return LoadedScene(
            result.scene,
            time.perf_counter() - started,
            reconstructed_now=True,
            info={
                "backend": result.scene.source.get("backend"),
                "cache_hit": result.cache_hit,
                "key": result.key,
                "points": result.scene.num_points,
            },
        )
