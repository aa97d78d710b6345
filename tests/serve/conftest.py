"""Serving fixtures: an ASGI app on a real loopback port (uvicorn in a thread)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from ..agent.conftest import room, room_images  # noqa: F401  (fixtures, registered by import)


@contextmanager
def running(app: Any) -> Iterator[str]:
    """Serve ``app`` with uvicorn on 127.0.0.1 (a free port); yields its base URL."""
    import uvicorn

    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        if time.monotonic() > deadline:
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    port = server.servers[0].sockets[0].getsockname()[1]
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=10)


class RoomBackend:
    """A real reconstructor that returns the demo room for any four images (offline)."""

    name = "room"
    weights_id = "room-v1"

    def __init__(self, scene) -> None:
        self.room = scene

    def reconstruct(self, images, settings, progress=None):
        assert len(images) == self.room.num_cameras
        return self.room


@pytest.fixture
def serve(room, tmp_path, monkeypatch):  # noqa: F811  (the room fixture)
    """``serve(backend_server)``: ``think3d serve``'s app over the demo room, on loopback."""
    from think3d.agent import Think3DAgent
    from think3d.serve.chat_endpoint import ServeSettings, build_app

    from ..agent.conftest import make_model

    monkeypatch.setenv("THINK3D_CACHE_DIR", str(tmp_path / "cache"))

    def start(backend_server, concurrency=16):
        agent = Think3DAgent(
            make_model(backend_server, attempts=2), reconstructor=RoomBackend(room)
        )
        settings = ServeSettings(
            name="think3d/scripted", out=tmp_path / "runs", concurrency=concurrency
        )
        return running(build_app(agent, settings))

    return start
