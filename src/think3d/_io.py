"""Files think3d writes: atomically (a temporary file in the target folder, fsync, then
``os.replace``), under names derived from untrusted text, inside the folder they belong to."""

from __future__ import annotations

import contextlib
import os
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

from think3d.errors import InvalidInputError, OutsideRootError
from think3d.limits import echo, plain_text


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


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically, credentials redacted
    (:func:`~think3d._redact.redact_text`) and lone surrogates replaced
    (:func:`~think3d.limits.plain_text`): every text file think3d writes goes through here."""
    from think3d._redact import redact_text

    atomic_write_bytes(path, plain_text(redact_text(text)).encode("utf-8"))


def json_text(value: Any, *, indent: int | None = None, allow_nan: bool = True) -> str:
    """``value`` as the JSON text think3d writes anywhere (files, result lines, HTTP bodies):
    every string redacted (:func:`~think3d._redact.redact_json`), lone surrogates replaced,
    non-ASCII text kept as it is."""
    import json

    from think3d._redact import redact_json

    text = json.dumps(redact_json(value), indent=indent, ensure_ascii=False, allow_nan=allow_nan)
    return plain_text(text)


def atomic_write_json(path: str | os.PathLike[str], value: Any, indent: int | None = 2) -> None:
    """Write ``value`` as JSON to ``path`` atomically (:func:`json_text`)."""
    atomic_write_bytes(path, (json_text(value, indent=indent) + "\n").encode("utf-8"))


def writable_folder(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` as a folder this process can write (made when missing), checked now: a server
    that saves into it refuses at start-up, not with an error per request later.

    Raises:
        InvalidInputError: the path is a file or lies under one, or cannot be written; the
            message names ``what`` (e.g. ``--out``).
    """
    import tempfile

    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except (FileExistsError, NotADirectoryError):
        raise InvalidInputError(
            f"{what} {echo(str(folder))}: it is a file or lies under one; name a folder"
        ) from None
    except OSError as exc:
        raise InvalidInputError(
            f"{what} {echo(str(folder))}: cannot be written ({exc.strerror or exc}); name a "
            "folder you can write"
        ) from None
    return folder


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
