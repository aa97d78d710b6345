"""Credentials never written down: URLs and texts are redacted before they are recorded.

A model URL may carry a key (``http://user:sk-...@host/v1``, ``...?key=...``). The client
keeps the real URL to send requests; everything recorded or printed (trajectories, configs,
results, log lines, error messages) carries :func:`redact_url`'s form instead.
"""

from __future__ import annotations

import logging
import re
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

__all__ = ["REDACTED", "RedactingFilter", "redact_text", "redact_url"]

REDACTED = "***"
_SECRET_WORDS = r"key|token|secret|password|passwd|auth|sig"
"""Query parameters whose names contain one of these hold credentials."""
_SECRET_PARAMETERS = re.compile(_SECRET_WORDS, re.IGNORECASE)
_USERINFO = re.compile(r"(?P<scheme>[A-Za-z][A-Za-z0-9+.\-]*://)[^\s/@]+@")
_QUERY_SECRET = re.compile(
    rf"(?P<name>[?&][^=&\s]*(?:{_SECRET_WORDS})[^=&\s]*=)[^&\s#]*", re.IGNORECASE
)


def redact_url(url: str) -> str:
    """``url`` without credentials: user info and secret-looking query values become ``***``."""
    try:
        parts = urlsplit(url)
        if not parts.netloc:  # not a URL with a host: the text patterns are all there is
            return redact_text(url)
        host = parts.hostname or ""
        netloc = f"{REDACTED}@" if parts.username or parts.password else ""
        netloc += f"[{host}]" if ":" in host else host
        if parts.port is not None:
            netloc += f":{parts.port}"
        query = urlencode(
            [
                (name, REDACTED if _SECRET_PARAMETERS.search(name) else value)
                for name, value in parse_qsl(parts.query, keep_blank_values=True)
            ],
            safe="*",
        )
        return urlunsplit((parts.scheme, netloc, parts.path, query, parts.fragment))
    except ValueError:  # e.g. a port that is not a number: fall back to the patterns
        return redact_text(url)


def redact_text(text: str) -> str:
    """``text`` with the credentials of every URL in it replaced by ``***``."""
    return _QUERY_SECRET.sub(rf"\g<name>{REDACTED}", _USERINFO.sub(rf"\g<scheme>{REDACTED}@", text))


class RedactingFilter(logging.Filter):
    """Redacts URLs in the records of HTTP client loggers (httpx logs each request's URL)."""

    def filter(self, record: logging.LogRecord) -> bool:
        # Positional arguments only: a mapping (``%(name)s`` formatting) is left as it is.
        if isinstance(record.args, tuple):
            record.args = tuple(_redacted(a) for a in record.args)
        record.msg = redact_text(str(record.msg))
        return True


def _redacted(value: object) -> object:
    """A log argument with its URLs redacted (as text); numbers and URL-free values as they are."""
    if isinstance(value, int | float):
        return value
    text = str(value)
    return redact_text(text) if "://" in text else value
