"""Files think3d writes: atomically (a temporary file in the target folder, fsync, then
``os.replace``), under names derived from untrusted text, inside the folder they belong to."""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from think3d.errors import InvalidInputError


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str]) -> Iterator[BinaryIO]:
    """Open a binary file that appears at ``path`` only once it has been written completely.

    A reader never sees a half-written file and a crash leaves the previous content in place;
    two writers of the same path race harmlessly (the last complete file wins).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path) as handle:
        handle.write(data)


def safe_name(text: str, max_length: int = 48) -> str:
    """A file name made from untrusted text (a data set's id, a model's output).

    ASCII letters, digits, ``-``, ``_`` and ``.`` are kept (cut to ``max_length``), anything
    else becomes ``_``; 8 hex digits of the text's SHA-256 follow, so that two texts never share
    a name (``a/b`` and ``a_b`` differ) and no name is ``..``, empty, or absolute.
    """
    kept = "".join(c if c.isascii() and (c.isalnum() or c in "-_.") else "_" for c in text)
    digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    return f"{kept[:max_length].lstrip('.')}-{digest}"


def inside(root: str | os.PathLike[str], path: str | os.PathLike[str]) -> Path:
    """``path`` resolved (symbolic links followed), checked to lie inside ``root``.

    Raises:
        InvalidInputError: the path leaves ``root`` (``..``, an absolute path, a link out).
    """
    base = Path(root).resolve()
    try:
        resolved = (base / path).resolve()
    except (OSError, ValueError) as exc:  # a NUL byte, a loop of links
        raise InvalidInputError(f"{path!r}: not a usable path ({exc})") from None
    if not resolved.is_relative_to(base):
        raise InvalidInputError(f"{path}: lies outside {base}; refusing to use it")
    return resolved
