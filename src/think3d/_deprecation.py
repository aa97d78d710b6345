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
    # One module per tool (0.2.0): think3d.agent.tool's names live in think3d.agent.tools.
    "think3d.agent.tool": {
        "ABLATIONS": "think3d.agent.tools:ABLATIONS",
        "Ablation": "think3d.agent.tools:Ablation",
        "RENDER_SIZE": "think3d.agent.tools:RENDER_SIZE",
        "RENDER_VIEW": "think3d.agent.tools:RENDER_VIEW",
        "RenderArgs": "think3d.agent.tools:RenderArgs",
        "ToolError": "think3d.agent.tools:ToolError",
        "ToolSpec": "think3d.agent.tools:ToolSpec",
        "VIEW_PRESETS": "think3d.agent.tools:VIEW_PRESETS",
        "ViewPreset": "think3d.agent.tools:ViewPreset",
        "camera_property": "think3d.agent.tools:camera_property",
        "caption": "think3d.agent.tools:caption",
        "check_camera": "think3d.agent.tools:check_camera",
        "coerce_number": "think3d.agent.tools:coerce_number",
        "read_arguments": "think3d.agent.tools:read_arguments",
        "refusal": "think3d.agent.tools:refusal",
        "render_tool_view": "think3d.agent.tools:render_tool_view",
        "validate_arguments": "think3d.agent.tools:validate_arguments",
        "tool_view_camera": "think3d.agent.tools:tool_view_camera",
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
