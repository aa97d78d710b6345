"""The limits think3d puts on what it reads, in one place (see docs/reliability.md).

Anything from outside (a model, a server, a data set, a file) is bounded before it costs
memory or time: an input past a limit is an error that names the limit, never an allocation
of whatever size the input asked for. Functions that take such inputs accept a keyword to
raise their limit where a user knows better (``load_scene(path, max_points=...)``).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

__all__ = [
    "ECHO_CHARS",
    "MAX_ARGUMENT_CHARS",
    "MAX_IMAGE_PIXELS",
    "MAX_NAMED_POINTS",
    "MAX_RECORD_NUMBER",
    "MAX_RENDER_SIDE",
    "MAX_REPLY_CHARS",
    "MAX_REQUEST_BYTES",
    "MAX_REQUEST_IMAGES",
    "MAX_REQUEST_PIXELS",
    "MAX_SCENE_BYTES",
    "MAX_SCENE_CAMERAS",
    "MAX_SCENE_POINTS",
    "MAX_TOOL_CALLS",
    "MAX_TURN_TOKENS",
    "MAX_VIDEO_FRAMES",
    "URL_FETCH_SECONDS",
    "bounded",
    "echo",
    "map_strings",
    "plain_json",
    "plain_text",
]

MAX_IMAGE_PIXELS = 50_000_000
"""Pixels of one input image (width × height), checked from its header before decoding
(below Pillow's own 89M-pixel warning, so the limit is ours and stated)."""

MAX_VIDEO_FRAMES = 256
"""Frames sampled from one video (VSI-Bench uses 7; 256 at 518 px is already ~10 GB of Pi3
activations)."""

MAX_REQUEST_BYTES = 64 * 1024**2
"""Bytes of one ``think3d serve`` request body, and of one image fetched from a URL."""

MAX_REQUEST_IMAGES = 64
"""Images in one ``think3d serve`` request."""

MAX_REQUEST_PIXELS = 200_000_000
"""Decoded pixels of all images of one request or tool call (serve, MCP, video frames): a few
kilobytes of 1-bit PNGs can decode to gigabytes; 200M RGB pixels are 600 MB."""

URL_FETCH_SECONDS = 30.0
"""Total seconds one image URL may take to arrive (``serve --fetch-urls``), however slowly it
trickles: a deadline for the whole body, not per read."""

MAX_SCENE_CAMERAS = 4096
"""Cameras of one scene file (videos give at most :data:`MAX_VIDEO_FRAMES`)."""

MAX_SCENE_POINTS = 10_000_000
"""Points in one scene file (Pi3 on 32 frames at 518 px gives about 6M before filtering)."""

MAX_SCENE_BYTES = 2 * 1024**3
"""Uncompressed bytes of one scene file, as its zip directory declares them."""

MAX_RENDER_SIDE = 4096
"""Long side of a rendered image in pixels."""

MAX_ARGUMENT_CHARS = 10_000
"""Characters of one tool call's arguments (a real call needs under 100)."""

MAX_REPLY_CHARS = 1_000_000
"""Characters of one model reply's text (2,048 tokens are about 10,000)."""

MAX_TURN_TOKENS = 1024
"""Tokens one model turn may generate: the paper's 1,024-token response limit, applied per
round as the authors' code does. The one default of evaluation, serving, ``ask`` and RL."""

MAX_RECORD_NUMBER = 10**15
"""The largest magnitude of a number read from a record (seconds, token counts, run numbers,
steps): far beyond any real run, and small enough that every mean and sum stays a float."""

MAX_NAMED_POINTS = 100
"""Named points (``locate``'s P1, P2, …) kept per episode or MCP scene; the oldest go first."""

MAX_TOOL_CALLS = 16
"""Tool calls read from one model reply; later ones are dropped."""

ECHO_CHARS = 80
"""Characters of a model's value repeated back in an error observation or a log line."""


def echo(value: object, limit: int = ECHO_CHARS) -> str:
    """``repr(value)``, cut to ``limit`` characters: what an error may repeat of an input.

    Never raises, whatever the value (an int too long for ``repr``, an object whose
    ``__repr__`` fails).
    """
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        return f"<an integer of about {int(value.bit_length() * 0.30103) + 1} digits>"
    try:
        text = repr(value) if not isinstance(value, str) else repr(value[: limit + 1])
    except Exception:  # a hostile __repr__; the type is still worth saying
        return f"<a {type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 1] + "…"


def bounded(value: object, limit: int = ECHO_CHARS) -> object:
    """``value`` itself when it is a small JSON scalar (kept for logs and analysis), else its
    bounded :func:`echo`: what a record may keep of an input."""
    if value is None or isinstance(value, bool | float):
        return value
    if isinstance(value, int) and value.bit_length() <= 64:
        return value
    if isinstance(value, str) and len(value) <= limit:
        return value
    return echo(value, limit)


_LONE_SURROGATE = re.compile("[\ud800-\udfff]")


def plain_text(text: str) -> str:
    """``text`` with each lone UTF-16 surrogate (``\\ud800`` is legal JSON, and undecodable
    command-line bytes arrive as surrogates) replaced by U+FFFD: the one rule where text enters
    think3d (JSON read from outside, tasks, model replies), so that every later step can encode
    it as UTF-8 (files, HTTP bodies, logs)."""
    return _LONE_SURROGATE.sub("\ufffd", text) if _LONE_SURROGATE.search(text) else text


def map_strings(value: Any, function: Callable[[str], str]) -> Any:
    """A JSON value (dicts, lists or tuples, strings, numbers) with ``function`` applied to
    every string in it, keys included; tuples become lists, as JSON writes them."""
    if isinstance(value, str):
        return function(value)
    if isinstance(value, dict):
        return {map_strings(k, function): map_strings(v, function) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [map_strings(v, function) for v in value]
    return value


def plain_json(value: Any) -> Any:
    """A parsed JSON value with :func:`plain_text` applied to every string in it."""
    return map_strings(value, plain_text)
