"""Viewer fixtures: the agent tests' room and its images."""

import asyncio
import threading
import time
from contextlib import contextmanager

from ..agent.conftest import room, room_images  # noqa: F401  (fixtures, registered by import)


@contextmanager
def browser_tab(viewer, timeout: float = 30.0):
    """A client of ``viewer`` as a browser tab is one (viser's websocket protocol: it connects
    with the version subprotocol and reports its camera); yields its panel."""
    import msgspec
    import viser
    import websockets
    from viser import _messages

    known = set(viewer.panels)
    stop = threading.Event()
    url = viewer.url.replace("http://", "ws://")

    async def run() -> None:
        protocol = [f"viser-v{viser.__version__}"]
        async with websockets.connect(url, subprotocols=protocol, max_size=None) as socket:
            camera = _messages.ViewerCameraMessage(
                (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0, 0.01, 100.0, 480, 640,
                (0.0, 0.0, 1.0), (0.0, -1.0, 0.0),
            )  # fmt: skip
            await socket.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
            while not stop.is_set():  # read what the server sends, as a tab does
                try:
                    await asyncio.wait_for(socket.recv(), 0.1)
                except TimeoutError:
                    continue

    thread = threading.Thread(target=lambda: asyncio.run(run()), daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout
    while not set(viewer.panels) - known:
        if time.monotonic() > deadline:
            raise RuntimeError("the tab never connected")
        time.sleep(0.05)
    (client_id,) = set(viewer.panels) - known
    try:
        yield viewer.panels[client_id]
    finally:
        stop.set()
        thread.join(timeout=5)
