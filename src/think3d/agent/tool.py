"""Deprecated: the tools moved to :mod:`think3d.agent.tools` (one module per tool); every name
this module had still works from here until think3d 0.3.0, with a ``DeprecationWarning``."""

from __future__ import annotations

from typing import Any

__all__: list[str] = []


def __getattr__(name: str) -> Any:
    from think3d._deprecation import moved_attribute

    return moved_attribute(__name__, name)
