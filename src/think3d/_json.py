"""The one checked JSON reader: text, files and JSONL from outside become values or one error.

``json.loads`` raises more than ``JSONDecodeError`` on hostile text: ``ValueError`` for an
integer over Python's 4,300-digit limit and ``RecursionError`` for deep nesting. Every reader
of JSON that think3d did not write itself in this process goes through here.
"""

from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path
from typing import Any

from think3d.errors import InvalidInputError
from think3d.limits import plain_json

__all__ = ["parse_json", "read_json", "read_json_value", "read_jsonl", "read_text"]


# A lone surrogate, escaped (``\ud800``) or raw (CESU-8 bytes, which json.loads passes).
_SURROGATE_TEXT = re.compile(r"\\u[dD][89a-fA-F]|[\ud800-\udfff]")
_SURROGATE_BYTES = re.compile(rb"\\u[dD][89a-fA-F]|\xed[\xa0-\xbf]")


def parse_json(text: str | bytes) -> tuple[Any, str | None]:
    """``(value, None)``, or ``(None, why)`` when ``text`` is not JSON that Python can hold.

    Lone surrogates in strings become U+FFFD (:func:`~think3d.limits.plain_text`): every
    value read here can be written back as UTF-8."""
    try:
        value = json.loads(text)
        pattern = _SURROGATE_BYTES if isinstance(text, bytes | bytearray) else _SURROGATE_TEXT
        return (plain_json(value) if pattern.search(text) else value), None  # type: ignore[arg-type]
    except json.JSONDecodeError as exc:
        return None, f"{exc.msg} at character {exc.pos}"
    except UnicodeDecodeError:
        return None, "it is not UTF-8 text"
    except ValueError:
        return None, "a number has too many digits"
    except RecursionError:
        return None, "it is nested too deeply"


MAX_JSON_BYTES = 512 * 1024**2
"""The largest JSON or JSONL file read whole (a results file of a long run is tens of MB)."""


def _read_text(path: Path, error: type[InvalidInputError]) -> str:
    try:
        # A FIFO or device in a file's place would block the reader forever, or never end.
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):
            if stat.S_ISDIR(info.st_mode):
                raise error(f"{path}: is a folder, not a file")
            raise error(f"{path}: not a regular file (a FIFO, socket or device)")
        if info.st_size > MAX_JSON_BYTES:
            raise error(f"{path}: {info.st_size / 1e6:.0f} MB; JSON files are read up to "
                        f"{MAX_JSON_BYTES / 1e6:.0f} MB")  # fmt: skip
        return path.read_text(encoding="utf-8")
    except InvalidInputError:
        raise
    except RuntimeError as exc:  # a loop of links (Python 3.11)
        raise error(f"{path}: cannot be read ({exc})") from None
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not a file") from None
    except UnicodeDecodeError as exc:
        line = bytes(exc.object[: exc.start]).count(b"\n") + 1
        raise error(
            f"{path}:{line}: not UTF-8 text (byte {exc.start}); save the file as UTF-8"
        ) from None
    except OSError as exc:
        raise error(f"{path}: cannot be read ({exc.strerror or exc})") from None


def read_text(
    path: str | os.PathLike[str], error: type[InvalidInputError] = InvalidInputError
) -> str:
    """A text file from outside, whole: a regular file (a FIFO would block forever), at most
    :data:`MAX_JSON_BYTES`, UTF-8 (else ``error`` naming the line of the first bad byte)."""
    return _read_text(Path(path), error)


def read_json(
    path: str | os.PathLike[str],
    what: str = "JSON file",
    error: type[InvalidInputError] = InvalidInputError,
) -> dict[str, Any]:
    """A JSON object from ``path``; anything else raises ``error`` naming the file."""
    value = read_json_value(path, what, error)
    if not isinstance(value, dict):
        raise error(f"{path}: not a readable {what} (the top level must be an object)")
    return value


def read_json_value(
    path: str | os.PathLike[str],
    what: str = "JSON file",
    error: type[InvalidInputError] = InvalidInputError,
) -> Any:
    """Any JSON value from ``path``; unreadable text raises ``error`` naming the file."""
    path = Path(path)
    value, problem = parse_json(_read_text(path, error))
    if problem is not None:
        raise error(f"{path}: not a readable {what} ({problem})")
    return value


def read_jsonl(
    path: str | os.PathLike[str], error: type[InvalidInputError] = InvalidInputError
) -> list[dict[str, Any]]:
    """Every non-blank line of a JSONL file as an object; a bad line raises ``error`` naming
    the file and its line number."""
    path = Path(path)
    rows = []
    # "\n" only: splitlines() also breaks at U+0085, U+2028 and other characters that JSON
    # writes raw inside strings (ensure_ascii=False), which would tear a line in two.
    for number, line in enumerate(_read_text(path, error).split("\n"), start=1):
        if not line.strip():
            continue
        value, problem = parse_json(line)
        if problem is not None:
            raise error(f"{path}:{number}: not valid JSON ({problem})")
        if not isinstance(value, dict):
            raise error(f"{path}:{number}: each line must be a JSON object")
        rows.append(value)
    return rows
