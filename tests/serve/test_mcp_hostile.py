"""`think3d mcp` against round 3's hostile inputs: malformed JSON-RPC over stdio, clients that
drop mid-body over HTTP, a cache with links in it, and thousands of named points."""

from __future__ import annotations

import json
import logging
import os
import select
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from think3d.agent.toolset import PointBook
from think3d.errors import InvalidInputError
from think3d.limits import MAX_NAMED_POINTS
from think3d.recon.cache import SceneCache
from think3d.synthetic import demo_room

from ..strategies import JSON_VALUES, fuzz

mcp = pytest.importorskip("mcp")

from think3d.serve.mcp_tools import (  # noqa: E402
    SceneStore,
    build_mcp_server,
    malformed_request_reply,
    whole_bodies,
)

INITIALIZE = {
    "jsonrpc": "2.0", "id": 1, "method": "initialize",
    "params": {"protocolVersion": "2025-06-18", "capabilities": {},
               "clientInfo": {"name": "t", "version": "1"}},
}  # fmt: skip


class _Stdio:
    """``think3d mcp`` over stdio, one JSON-RPC line at a time."""

    def __init__(self, tmp_path: Path) -> None:
        env = {**os.environ, "THINK3D_CACHE_DIR": str(tmp_path / "cache")}
        self.process = subprocess.Popen(
            [sys.executable, "-m", "think3d", "mcp", "--root", str(tmp_path)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, env=env,
        )  # fmt: skip

    def send(self, line: str) -> None:
        assert self.process.stdin is not None
        self.process.stdin.write(line + "\n")
        self.process.stdin.flush()

    def answer(self, timeout: float = 20.0) -> dict | None:
        assert self.process.stdout is not None
        ready, _, _ = select.select([self.process.stdout], [], [], timeout)
        return json.loads(self.process.stdout.readline()) if ready else None

    def close(self) -> None:
        self.process.kill()
        self.process.communicate(timeout=10)


@pytest.fixture
def stdio(tmp_path):
    server = _Stdio(tmp_path)
    server.send(json.dumps(INITIALIZE))
    assert server.answer(60)["id"] == 1
    server.send(json.dumps({"jsonrpc": "2.0", "method": "notifications/initialized"}))
    yield server
    server.close()


def test_a_lone_surrogate_over_stdio_is_plain_text(stdio):
    stdio.send('{"jsonrpc": "2.0", "id": 5, "method": "tools/call", "params": {"name": '
               '"scene_info", "arguments": {"scene_id": "x\\ud800"}}}')  # fmt: skip
    answer = stdio.answer()
    assert answer is not None and answer["id"] == 5
    assert answer["result"]["isError"] and "\ufffd" in json.dumps(answer, ensure_ascii=False)


@pytest.mark.parametrize(
    ("line", "code", "request_id"),
    [
        ('{"jsonrpc": "2.0", "id": 7, "method": "tools/call", "params": [1, 2]}', -32602, 7),
        ('{"jsonrpc": "2.0", "id": "x", "method": "tools/list", "params": "p"}', -32602, "x"),
        ('{"jsonrpc": "2.0", "id": 8, "method": "tools/call", "params": 5}', -32602, 8),
        ('{"jsonrpc": "2.0", "id": 9.5, "method": "tools/list"}', -32600, None),
        ('{"jsonrpc": "1.0", "id": 10, "method": "tools/list"}', -32600, 10),
        ("[1, 2]", -32600, None),
        ("not json", -32700, None),
    ],
)
def test_every_malformed_request_over_stdio_is_answered(stdio, line, code, request_id):
    stdio.send(line)
    answer = stdio.answer()
    assert answer is not None, "the client would wait forever"
    assert answer["error"]["code"] == code and answer["id"] == request_id
    # The server goes on answering well-formed requests.
    stdio.send(json.dumps({"jsonrpc": "2.0", "id": 99, "method": "tools/list"}))
    assert stdio.answer()["id"] == 99


@fuzz(scale=3)
@given(
    message=st.fixed_dictionaries(
        {},
        optional={
            "jsonrpc": st.sampled_from(["2.0", "1.0", 2]),
            "id": st.one_of(st.integers(), st.text(max_size=5), st.floats(), st.none()),
            "method": st.one_of(st.sampled_from(["tools/call", "tools/list", "ping"]), JSON_VALUES),
            "params": JSON_VALUES,
            "result": JSON_VALUES,
        },
    )
)
def test_a_request_the_sdk_refuses_always_gets_a_reply(message):
    from mcp_types import JSONRPCRequest, jsonrpc_message_adapter

    line = json.dumps(message)
    reply = malformed_request_reply(line)
    try:
        parsed = jsonrpc_message_adapter.validate_json(line, by_name=False)
        sdk_answers = isinstance(parsed, JSONRPCRequest)  # else dropped, or a notification
    except ValueError:
        sdk_answers = False
    is_request = "method" in message and "id" in message and "result" not in message
    if is_request and not sdk_answers and reply is None:
        assert "error" in message  # a reply of the client's, never answered
    if is_request and not sdk_answers and "error" not in message:
        assert reply is not None and reply["jsonrpc"] == "2.0"
        assert reply["error"]["code"] in (-32600, -32602)
    if reply is not None:
        assert set(reply) == {"jsonrpc", "id", "error"}
        json.dumps(reply)  # writable as it is


def test_http_clients_that_drop_mid_body_leave_no_traceback(tmp_path, caplog):
    from .conftest import running

    app = whole_bodies(build_mcp_server(SceneStore(roots=[tmp_path])).streamable_http_app())
    with caplog.at_level(logging.DEBUG), running(app) as base:
        port = int(base.rsplit(":", 1)[1])
        for _ in range(20):
            with socket.create_connection(("127.0.0.1", port)) as connection:
                connection.sendall(
                    b"POST /mcp HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                    b"Accept: application/json, text/event-stream\r\nContent-Length: 1000\r\n\r\n"
                    b'{"jsonrpc":'
                )
        time.sleep(0.5)
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR or r.exc_info]


def test_the_cache_never_follows_a_link_out(tmp_path):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    cache = SceneCache(tmp_path / "cache")
    key = "ab" + "0" * 62
    scene = demo_room(32, 24).with_source({"cache_key": key})
    scene.save(outside / f"{key}.npz")
    (tmp_path / "cache" / "scenes").mkdir(parents=True)
    (tmp_path / "cache" / "scenes" / "ab").symlink_to(outside)
    assert cache.get(key) is None
    assert (outside / f"{key}.npz").exists()  # neither read nor deleted
    cache.put(key, scene)
    assert sorted(p.name for p in outside.iterdir()) == [f"{key}.npz"]
    # A dangling link and a loop in the cache: listing skips them.
    (tmp_path / "cache" / "scenes" / "cd").symlink_to(tmp_path / "gone")
    (tmp_path / "cache" / "scenes" / "ee").mkdir()
    (tmp_path / "cache" / "scenes" / "ee" / ("ee" + "1" * 62 + ".npz")).symlink_to(tmp_path / "x")
    (tmp_path / "cache" / "scenes" / "ff").symlink_to(tmp_path / "cache" / "scenes" / "ff")
    assert cache.entries() == []
    store = SceneStore(roots=[tmp_path], cache=cache)
    assert store.cached_ids() == []


def test_named_points_and_what_an_error_lists_are_bounded():
    from think3d.spatial import locate

    scene = demo_room(32, 24)
    book = PointBook()
    found = locate(scene, 1, x=500.0, y=500.0)
    for k in range(3_000):
        book.add(replace(found, point=book.next_name(), label=f"label {k}" * 5))
    assert len(book.points) == MAX_NAMED_POINTS and book.next_name() == "P3001"
    assert book.place(scene, "P3000").name == "P3000"
    with pytest.raises(InvalidInputError) as caught:
        book.place(scene, "P1")
    assert len(str(caught.value)) < 1_000 and "earlier" in str(caught.value)


def test_an_http_body_over_the_sdks_limit_is_refused_as_it_passes(tmp_path):
    import urllib.error
    import urllib.request

    from .conftest import running

    app = whole_bodies(build_mcp_server(SceneStore(roots=[tmp_path])).streamable_http_app())
    with running(app) as base:
        request = urllib.request.Request(f"{base}/mcp", data=b"x" * (5 * 1024 * 1024),
                                         headers={"content-type": "application/json"})  # fmt: skip
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(request, timeout=30)
    refused.value.close()
    assert refused.value.code == 413


def test_an_oversized_body_is_read_to_its_end_before_the_413():
    """Closing a connection with the body half unread resets it, and the client sees a reset
    instead of the 413: the rest is read (and dropped) first, within a bound."""
    import asyncio

    chunks = [{"type": "http.request", "body": b"x" * 1000, "more_body": True} for _ in range(9)]
    chunks.append({"type": "http.request", "body": b"", "more_body": False})
    received, sent = [], []

    events = []

    async def receive():
        received.append(1)
        events.append("receive")
        return chunks[len(received) - 1]

    async def send(message):
        sent.append(message)
        events.append("send")

    async def never(scope, receive, send):
        raise AssertionError("the app must not see an oversized body")

    guarded = whole_bodies(never, max_bytes=2500)
    asyncio.run(guarded({"type": "http", "method": "POST"}, receive, send))
    assert sent[0]["status"] == 413 and len(received) == len(chunks)
    assert events.index("send") > len(chunks) - 1  # the whole body read before the answer
    received.clear()
    endless = whole_bodies(never, max_bytes=10)  # a body without end: read within the bound

    async def forever():
        received.append(1)
        return {"type": "http.request", "body": b"x" * 10, "more_body": True}

    asyncio.run(endless({"type": "http", "method": "POST"}, forever, send))
    assert len(received) <= 9
