"""Content-addressed cache of reconstructions.

Key: SHA-256 of the ordered decoded image pixels (with their shapes), the backend, its weights
id and the settings. Entries are scene ``.npz`` files written atomically (temporary file, then
rename), so two processes writing one key race harmlessly. A file entry that fails to load
(damaged, a bad ``format_version``) or whose stored key differs is deleted and rebuilt, never
returned. The cache removes only regular files at its own entry paths: a folder or a link in an
entry's place is something it did not write, so it is neither read nor removed (the scene is
then used uncached, with a warning); the same holds for a link in place of the ``scenes``
folder or one of its shard folders, which would lead the cache's reads and deletions outside
its root. A cache that cannot be written (read-only, disk full)
costs only the caching: the finished reconstruction is returned uncached, with a warning.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from think3d.errors import InvalidInputError, SceneFileError
from think3d.limits import echo
from think3d.scene import Scene, load_scene

__all__ = ["SceneCache", "cache_key", "default_cache_dir"]

logger = logging.getLogger(__name__)
_VERSION = "think3d-scene-cache-v1"
_KEY = re.compile(r"[0-9a-f]{64}")


def default_cache_dir() -> Path:
    """``$THINK3D_CACHE_DIR``, else ``$XDG_CACHE_HOME/think3d``, else ``~/.cache/think3d``."""
    if os.environ.get("THINK3D_CACHE_DIR"):
        return Path(os.environ["THINK3D_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "think3d"


def image_digest(image: np.ndarray) -> str:
    """SHA-256 of an RGB image's shape and pixels (PNG or JPEG metadata does not matter)."""
    digest = hashlib.sha256(repr(image.shape).encode())
    digest.update(np.ascontiguousarray(image).tobytes())
    return digest.hexdigest()


def cache_key(
    images: Sequence[np.ndarray], backend: str, weights_id: str, settings: dict[str, Any]
) -> str:
    """The content address of a reconstruction of ``images``."""
    return key_of_digests([image_digest(i) for i in images], backend, weights_id, settings)


def key_of_digests(
    digests: Sequence[str], backend: str, weights_id: str, settings: dict[str, Any]
) -> str:
    """:func:`cache_key` from the images' :func:`image_digest` values (hashed once by a caller
    that also records them)."""
    digest = hashlib.sha256(_VERSION.encode())
    header = {"backend": backend, "weights": weights_id, "settings": settings}
    digest.update(json.dumps(header, sort_keys=True).encode())
    for image in digests:
        digest.update(image.encode())
    return digest.hexdigest()


class SceneCache:
    """Scenes stored under ``root/scenes/<key[:2]>/<key>.npz``."""

    def __init__(self, root: str | os.PathLike[str] | None = None) -> None:
        self.root = Path(root) if root is not None else default_cache_dir()

    def path(self, key: str) -> Path:
        """Where ``key``'s scene lives. A key is untrusted text (trajectories and run files
        carry keys): anything but a 64-digit lowercase hex digest is refused before a path is
        built, so that no key can name a file outside the cache (``/etc/x``, ``../..``)."""
        if not (isinstance(key, str) and _KEY.fullmatch(key)):
            raise InvalidInputError(f"cache key {echo(key)}: not a SHA-256 hex digest")
        return self.root / "scenes" / key[:2] / f"{key}.npz"

    def _linked_folder(self, key: str) -> Path | None:
        """The first of the entry's folders under the root that is a link (not the cache's
        own folder: it may lead anywhere), or ``None``."""
        for folder in (self.root / "scenes", self.root / "scenes" / key[:2]):
            if folder.is_symlink():
                return folder
        return None

    def entries(self) -> list[Path]:
        """The entry files the cache holds (newest first): regular files in real folders, never
        through a link; a dangling link, a loop or an unreadable folder is skipped."""
        found: list[tuple[float, Path]] = []
        scenes = self.root / "scenes"
        if scenes.is_symlink():
            return []
        try:
            shards = [e for e in os.scandir(scenes) if e.is_dir(follow_symlinks=False)]
        except OSError:
            return []
        for shard in shards:
            try:
                with os.scandir(shard.path) as files:
                    for entry in files:
                        if entry.name.endswith(".npz") and entry.is_file(follow_symlinks=False):
                            found.append((entry.stat(follow_symlinks=False).st_mtime,
                                          Path(entry.path)))  # fmt: skip
            except OSError:
                continue
        return [path for _, path in sorted(found, key=lambda item: item[0], reverse=True)]

    def get(self, key: str) -> Scene | None:
        """The cached scene, or ``None`` when absent or unreadable (such an entry is removed)."""
        path = self.path(key)
        linked = self._linked_folder(key)
        if linked is not None:
            logger.warning("ignoring the cache entry under %s: the folder is a link", linked)
            return None
        if not path.exists() and not path.is_symlink():
            return None
        if path.is_symlink() or not path.is_file():
            # Not written by the cache (it writes regular files): never followed, never removed.
            logger.warning("ignoring %s: not a regular file the cache wrote", path)
            return None
        try:
            scene = load_scene(path)
            if scene.source.get("cache_key") != key:
                raise SceneFileError(f"{path}: stored key does not match")
        except (SceneFileError, OSError) as exc:
            logger.warning("discarding an unreadable cache entry: %s", exc)
            _remove(path)
            return None
        return scene

    def put(self, key: str, scene: Scene) -> Scene:
        """Store ``scene`` (with ``cache_key`` in its source) and return what was stored.

        When the cache cannot be written, the scene is returned all the same (logged).
        """
        stored = scene.with_source({**scene.source, "cache_key": key})
        path = self.path(key)
        linked = self._linked_folder(key)
        if linked is not None:
            logger.warning("not caching under %s: the folder is a link", linked)
            return stored
        if path.is_symlink() or (path.exists() and not path.is_file()):
            logger.warning("not caching over %s: not a regular file the cache wrote", path)
            return stored
        try:
            stored.save(path)
        except OSError as exc:
            logger.warning(
                "could not write the reconstruction cache (%s); the scene is used uncached. Set "
                "THINK3D_CACHE_DIR to a writable folder to keep reconstructions",
                exc.strerror or exc,
            )
        return stored


def _remove(path: Path) -> None:
    """Delete a cache entry file (never a folder or a link: see the module docstring); never
    raises."""
    try:
        if path.is_file() and not path.is_symlink():
            path.unlink(missing_ok=True)
    except OSError as exc:
        logger.warning("could not remove the cache entry %s: %s", path, exc.strerror or exc)
