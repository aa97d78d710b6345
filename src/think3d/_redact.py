"""Credentials never written down: URLs and texts are redacted before they are recorded.

A model URL may carry a key (``http://user:sk-...@host/v1``, ``...?key=...``). The client
keeps the real URL to send requests; everything recorded or printed (trajectories, configs,
results, log lines, error messages, HTTP responses) carries :func:`redact_url`'s form instead.

Patterns alone cannot know a credential once it has left its URL: a server that answers 401
and repeats the ``user:KEY`` it received, or the key of ``--api-key`` quoted in an error. So
every credential a model is built with is registered (:func:`register_secret`,
:func:`register_url_credentials`), and :func:`redact_text`, the one redaction that every writer
of a file, a log line or a response goes through, removes each registered value wherever it
appears (also percent-encoded, and as the base64 of a Basic ``Authorization`` header).
"""

from __future__ import annotations

import base64
import logging
import re
import threading
from typing import Any
from urllib.parse import parse_qsl, quote, unquote, urlencode, urlsplit, urlunsplit

from think3d.limits import map_strings

__all__ = [
    "REDACTED",
    "RedactingFilter",
    "redact_json",
    "redact_text",
    "redact_url",
    "register_secret",
    "register_url_credentials",
]

REDACTED = "***"
_SECRET_WORDS = r"key|token|secret|password|passwd|auth|sig"
"""Query parameters whose names contain one of these hold credentials."""
_SECRET_PARAMETERS = re.compile(_SECRET_WORDS, re.IGNORECASE)
# Both patterns take linear time on any text (bounded runs, no nested repetition): they run on
# request bodies and model replies, where a quadratic pattern is a way to freeze a server.
# Quotes end a match too: a URL quoted in a text stops at its quote.
_USERINFO = re.compile(r"(?P<scheme>[A-Za-z][A-Za-z0-9+.\-]{0,31}://)[^\s/@\"'<>]+@")
_QUERY_PARAMETER = re.compile(r"(?P<name>[?&][^=&?#\s\"'<>]{1,64}=)(?P<value>[^&?#\s\"'<>]*)")


MIN_SECRET_CHARS = 8
"""Shorter values are not registered: the registry is the process's, and replacing every
"test" (a toy key) in every later file would mangle paths and data; real API keys are tens of
characters long."""
_PLACEHOLDER_KEYS = frozenset({"EMPTY", "none", "None", "dummy"})
"""What local servers are given when they need no key: not secrets."""
_secrets: tuple[str, ...] = ()  # longest first, so that "user:KEY" goes before "KEY"
_secrets_lock = threading.Lock()


def register_secret(value: str | None) -> None:
    """Remember ``value`` as a credential of this process: from now on :func:`redact_text`
    replaces it (and its percent-encoded form) wherever it appears."""
    global _secrets
    if not value or len(value) < MIN_SECRET_CHARS or value in _PLACEHOLDER_KEYS:
        return
    forms = {value, quote(value, safe=""), unquote(value)}
    with _secrets_lock:
        known = set(_secrets) | {f for f in forms if len(f) >= MIN_SECRET_CHARS}
        _secrets = tuple(sorted(known, key=len, reverse=True))
        _redact_log_records()


_factory_installed = False


def _redact_log_records() -> None:
    """From the first registered credential on, every log record of the process is made
    redacted (message, arguments and traceback text), whichever logger and handler it goes
    to: a logger's own filter would miss its children's records and other libraries' handlers
    (uvicorn's, the MCP SDK's). Installed once, wrapping the record factory in place."""
    global _factory_installed
    if _factory_installed:
        return
    _factory_installed = True
    previous = logging.getLogRecordFactory()
    redacting = RedactingFilter()

    def factory(*args: Any, **kwargs: Any) -> logging.LogRecord:
        record = previous(*args, **kwargs)
        redacting.filter(record)
        if record.exc_info and not record.exc_text:
            record.exc_text = redact_text(logging.Formatter().formatException(record.exc_info))
        return record

    logging.setLogRecordFactory(factory)


def register_url_credentials(url: str | None) -> None:
    """Register the credentials a URL carries: its user info (the password, or a lone user
    name, which is then the token), the Basic ``Authorization`` value an HTTP client makes of
    them, and the values of its secret-looking query parameters."""
    if not url:
        return
    try:
        parts = urlsplit(str(url))
        username, password = parts.username, parts.password
        query = parse_qsl(parts.query, keep_blank_values=True)
    except ValueError:
        return
    if password:
        register_secret(password)
        user_pass = f"{unquote(username or '')}:{unquote(password)}"
        register_secret(user_pass)
        register_secret(base64.b64encode(user_pass.encode("utf-8", "replace")).decode())
    elif username:
        register_secret(username)
        lone = f"{unquote(username)}:"  # what a client sends for a URL with a user name only
        register_secret(base64.b64encode(lone.encode("utf-8", "replace")).decode())
    for name, value in query:
        if _SECRET_PARAMETERS.search(name):
            register_secret(value)


def _without_secrets(text: str) -> str:
    for secret in _secrets:
        if secret in text:
            text = text.replace(secret, REDACTED)
    return text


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
        return _without_secrets(
            urlunsplit((parts.scheme, netloc, parts.path, query, parts.fragment))
        )
    except ValueError:  # e.g. a port that is not a number: fall back to the patterns
        return redact_text(url)


def redact_text(text: str) -> str:
    """``text`` with the credentials of every URL in it, and every registered credential,
    replaced by ``***``."""
    if "://" in text:
        text = _USERINFO.sub(rf"\g<scheme>{REDACTED}@", text)
    if "=" in text:
        text = _QUERY_PARAMETER.sub(_redact_parameter, text)
    return _without_secrets(text)


def redact_json(value: Any) -> Any:
    """A JSON value (dicts, lists, strings, numbers) with :func:`redact_text` applied to every
    string in it, keys included: what every JSON file and response body is written from."""
    return map_strings(value, redact_text)


def _redact_parameter(match: re.Match[str]) -> str:
    name = match["name"]
    return name + REDACTED if _SECRET_PARAMETERS.search(name) else match[0]


class RedactingFilter(logging.Filter):
    """Redacts URLs in the records of HTTP client loggers (httpx logs each request's URL)."""

    def filter(self, record: logging.LogRecord) -> bool:
        # Positional arguments only: a mapping (``%(name)s`` formatting) is left as it is.
        if isinstance(record.args, tuple):
            record.args = tuple(_redacted(a) for a in record.args)
        record.msg = redact_text(str(record.msg))
        return True


def _redacted(value: object) -> object:
    """A log argument with its credentials redacted (as text); numbers and values without any
    as they are."""
    if isinstance(value, int | float):
        return value
    text = str(value)
    redacted = redact_text(text)
    return redacted if redacted != text else value  # unchanged: the object itself, for %r/%d
