"""Files think3d writes: atomically (a temporary file in the target folder, fsync, then
``os.replace``), under names derived from untrusted text, inside the folder they belong to."""

from __future__ import annotations

import contextlib
import os
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from think3d.errors import InvalidInputError, OutsideRootError
from think3d.limits import echo


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str]) -> Iterator[BinaryIO]:
    """Open a binary file that appears at ``path`` only once it has been written completely.

    A reader never sees a half-written file and a crash leaves the previous content in place;
    two writers of the same path race harmlessly (the last complete file wins).
    """
    import tempfile  # here, not at import: 3 ms that a process that only renders never needs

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
    import hashlib  # here, not at import (6 ms)

    digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    return f"{kept[:max_length].lstrip('.')}-{digest}"


MAX_NAME_BYTES = 255
"""The longest file-name component any common file system takes (ext4, APFS, NTFS)."""


def inside(root: str | os.PathLike[str], path: str | os.PathLike[str]) -> Path:
    """``path`` resolved (symbolic links followed), checked to lie inside ``root`` and to be
    a regular file, a folder or nothing yet: the one boundary for paths that come from data.

    Raises:
        OutsideRootError: the path leaves ``root`` (``..``, an absolute path, a link out).
        InvalidInputError: the path is a loop of links, has a name too long for a file
            system, or is a FIFO, socket or device (which would block a reader forever or
            stream without end).
    """
    shown = echo(str(path))
    if any(
        len(part.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES for part in Path(path).parts
    ):
        raise InvalidInputError(f"{shown}: a name longer than {MAX_NAME_BYTES} bytes")
    try:
        base = Path(root).resolve()
        resolved = (base / path).resolve()
        try:
            kind: int | None = resolved.stat().st_mode
        except FileNotFoundError:  # nothing there yet: a file about to be written
            kind = None
    # A NUL byte (ValueError), a loop of links (RuntimeError on Python 3.11, OSError ELOOP
    # later), a name the system refuses (OSError).
    except (OSError, ValueError, RuntimeError) as exc:
        raise InvalidInputError(f"{shown}: not a usable path ({exc})") from None
    if not resolved.is_relative_to(base):
        raise OutsideRootError(f"{shown}: lies outside {base}; refusing to use it")
    if kind is not None and not (stat.S_ISREG(kind) or stat.S_ISDIR(kind)):
        raise InvalidInputError(f"{shown}: not a regular file or folder (a FIFO, socket or device)")
    return resolved
