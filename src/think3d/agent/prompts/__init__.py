"""Prompt templates (package data), rendered with Jinja2; a missing variable is an error."""

from __future__ import annotations

import functools
from importlib import resources
from typing import Any

from think3d.errors import MissingDependencyError

__all__ = ["render_prompt"]


@functools.cache
def _environment() -> Any:
    try:
        import jinja2
    except ImportError as exc:
        raise MissingDependencyError("prompts need Jinja2: pip install 'think3d[agent]'") from exc
    return jinja2.Environment(
        loader=jinja2.FunctionLoader(_load),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=False,
        autoescape=False,
    )


def _load(name: str) -> str:
    return resources.files(__package__).joinpath(f"{name}.j2").read_text(encoding="utf-8")


def render_prompt(name: str, **variables: Any) -> str:
    """Render ``prompts/<name>.j2``; raises if the template uses an unset variable."""
    return _environment().get_template(name).render(**variables).strip()
