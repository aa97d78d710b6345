"""Renamed public names keep working for one minor version, with a warning naming the new one.

Users build on the public API (``think3d.__all__`` and the documented module APIs); a script
written against the previous release must not break with a bare ``TypeError`` or
``ImportError``. Each rename is recorded here once (:data:`MOVED` for names that moved
between modules, :func:`renamed_keyword` for keywords) and in ``CHANGELOG.md``;
``tests/test_public_api.py`` fails when a public name disappears without one.
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any, TypeVar

__all__ = ["REMOVED_IN", "moved_attribute", "renamed_keyword", "warn_renamed"]

REMOVED_IN = "0.3.0"
"""The release that drops the names deprecated in this one (one minor version later)."""

T = TypeVar("T")

MOVED: dict[str, dict[str, str]] = {
    # module → {old name: "new.module:new_name"}
    "think3d.recon": {
        "load_images": "think3d.images:load_images",
        "sample_video_frames": "think3d.images:sample_video_frames",
    },
}
"""Public names that moved to another module: the old module still gives them."""


def warn_renamed(old: str, new: str, stacklevel: int = 3) -> None:
    """The one deprecation warning: ``old`` is deprecated, use ``new``."""
    warnings.warn(
        f"{old} is deprecated and will be removed in think3d {REMOVED_IN}; use {new}",
        DeprecationWarning,
        stacklevel=stacklevel,
    )


def moved_attribute(module: str, name: str) -> Any:
    """A module's ``__getattr__`` for its :data:`MOVED` names (with the warning); any other
    name raises the usual ``AttributeError``."""
    target = MOVED.get(module, {}).get(name)
    if target is None:
        raise AttributeError(f"module {module!r} has no attribute {name!r}")
    where, new_name = target.split(":")
    warn_renamed(f"{module}.{name}", f"{where}.{new_name}")
    return getattr(importlib.import_module(where), new_name)


def renamed_keyword(
    function: str, old: str, old_value: T | None, new: str, new_value: T | None
) -> T | None:
    """The value of keyword ``new`` of ``function`` when a caller may still pass the old one,
    ``old`` (with the warning); both at once is an error."""
    if old_value is None:
        return new_value
    if new_value is not None:
        from think3d.errors import InvalidInputError

        raise InvalidInputError(f"{function}: pass {new}= only ({old}= is its deprecated name)")
    warn_renamed(f"{function}({old}=...)", f"{function}({new}=...)", stacklevel=4)
    return old_value
