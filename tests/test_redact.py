"""Credentials are redacted from URLs, texts and HTTP client log records."""

from __future__ import annotations

import logging

import pytest

from think3d._redact import RedactingFilter, redact_text, redact_url


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("http://user:sk-abc@host:8000/v1", "http://***@host:8000/v1"),
        ("http://sk-abc@host/v1/", "http://***@host/v1/"),
        ("https://x.com/v1?key=SECRET&a=1", "https://x.com/v1?key=***&a=1"),
        ("http://h:notaport@x/v1", "http://***@x/v1"),
        ("http://[::1]:80/v1", "http://[::1]:80/v1"),
        ("localhost:8000", "localhost:8000"),
    ],
)
def test_urls_lose_their_credentials(url, expected):
    assert redact_url(url) == expected


def test_texts_and_log_records_lose_them_too():
    assert redact_text("m@http://u:sk-1@h/v1 failed") == "m@http://***@h/v1 failed"
    record = logging.LogRecord(
        "httpx", 20, "f", 1, "%s %s %d", ("POST", "http://u:sk-1@h/v1", 200), None
    )
    RedactingFilter().filter(record)
    assert record.getMessage() == "POST http://***@h/v1 200"
    mapping = logging.LogRecord("httpx", 20, "f", 1, "status %(code)s", ({"code": 200},), None)
    RedactingFilter().filter(mapping)
    assert mapping.getMessage() == "status 200"  # %(name)s formatting still works
