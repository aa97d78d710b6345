"""The viewer against hostile pages and data: foreign origins, tokens, HTML in data and replies,
a model field that names another server, many clicks on Ask, an episode's far viewpoints."""

from __future__ import annotations

import asyncio
import threading
import time

import numpy as np
import pytest

pytest.importorskip("viser")

from think3d.agent.build import AgentSettings
from think3d.agent.tools import RENDER_VIEW, RenderArgs, tool_view_camera
from think3d.errors import InvalidInputError
from think3d.models.spec import parse_model_spec, resolve_api_key
from think3d.viz.viewer import EpisodeView, Think3DViewer, initial_camera, plain

from ..chat_server import ChatServer, reply
from .test_viewer import free_port


def _handshake(viewer: Think3DViewer, origin: str | None, query: str = "") -> bool:
    """Whether a websocket client with this Origin header gets a panel (and stays open)."""
    import msgspec
    import viser
    import websockets
    from viser import _messages

    known = set(viewer.panels)
    url = f"ws://127.0.0.1:{viewer.server.get_port()}/{query}"
    headers = {"Origin": origin} if origin else {}

    async def run() -> bool:
        protocol = [f"viser-v{viser.__version__}"]
        async with websockets.connect(url, subprotocols=protocol, additional_headers=headers,
                                      max_size=None) as socket:  # fmt: skip
            camera = _messages.ViewerCameraMessage(
                (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0, 0.01, 100.0, 480, 640,
                (0.0, 0.0, 1.0), (0.0, -1.0, 0.0),
            )  # fmt: skip
            try:  # as a tab does: viser makes a client's handle on its first camera message
                await socket.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
            except websockets.ConnectionClosed:
                return False
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and not set(viewer.panels) - known:
                try:
                    await asyncio.wait_for(socket.recv(), 0.2)
                except TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    break
            await asyncio.sleep(0.3)
            return bool(set(viewer.panels) - known) and socket.close_code is None

    return asyncio.run(run())


@pytest.fixture
def viewer(room):
    opened = Think3DViewer(room, port=free_port(), max_points=2_000)
    yield opened
    opened.stop()


def test_a_foreign_page_cannot_drive_the_viewer(viewer):
    assert not _handshake(viewer, "http://evil.example")
    assert not _handshake(viewer, f"http://evil.example:{viewer.server.get_port()}")
    assert not _handshake(viewer, "null")
    assert _handshake(viewer, f"http://127.0.0.1:{viewer.server.get_port()}")
    assert _handshake(viewer, f"http://localhost:{viewer.server.get_port()}")
    assert _handshake(viewer, None)  # not a browser


def test_beyond_loopback_a_token_is_required(room):
    for host in ("0.0.0.0", "127.0.0.2"):  # as for think3d mcp: loopback names only
        with pytest.raises(InvalidInputError, match="--token"):
            Think3DViewer(room, host=host, port=free_port())
    guarded = Think3DViewer(room, host="127.0.0.1", port=free_port(), token="s3cret-token")
    try:
        assert guarded.url.endswith("/?token=s3cret-token")
        assert not _handshake(guarded, None)
        assert not _handshake(guarded, None, "?token=wrong")
        assert _handshake(guarded, None, "?token=s3cret-token")
    finally:
        guarded.stop()


def test_think3d_view_beyond_loopback_without_a_token_is_refused(tmp_path, room):
    from .test_viewer import think3d

    scene = room.save(tmp_path / "room.npz")
    result = think3d(
        "view", str(scene), "--host", "0.0.0.0", "--port", str(free_port()), cwd=tmp_path
    )
    assert result.returncode == 2 and "--token" in result.stderr


def test_data_and_replies_are_shown_as_text(room, viewer):
    titled = Think3DViewer(room, port=free_port(), title='<img src="http://127.0.0.1:1/x">')
    try:
        assert "<img" not in plain(titled.title) and "&lt;img" in plain(titled.title)
    finally:
        titled.stop()
    assert plain("![x](http://127.0.0.1:1/y) `code`") == "!\\[x\\](http://127.0.0.1:1/y) \\`code\\`"
    from think3d.agent.episode import ModelStep
    from think3d.models.base import ModelReply

    panel = viewer.open_panel()
    hostile = ModelReply(text='<img src=x onerror="alert(1)">![](http://e/z)')
    panel._show_step(ModelStep(hostile, ()))
    assert "<img" not in panel.log.content and "![](" not in panel.log.content


def test_the_panel_asks_only_the_configured_model(room, room_images, tmp_path, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-user-openai-key-91c2")
    with ChatServer(responder=lambda body: reply("<answer>A</answer>")) as foreign:
        viewer = Think3DViewer(room, port=free_port(), images=room_images, out=tmp_path)
        try:
            panel = viewer.open_panel()
            assert not hasattr(panel, "model")  # no field to type a model (and a server) into
            assert panel.ask("Where?", ["l", "r"]) is None  # no --model: nothing is asked
            assert "--model" in panel.status.content
        finally:
            viewer.stop()
        # A spec naming another server gets no key from the environment.
        spec = parse_model_spec(f"openai:m@{foreign.base_url}")
        assert resolve_api_key(spec, None) == "EMPTY"
        monkeypatch.setenv("OPENAI_BASE_URL", foreign.base_url)
        assert resolve_api_key(spec, None) == "sk-user-openai-key-91c2"  # configured together
        hosted = parse_model_spec("openai:gpt-4.1")
        assert resolve_api_key(hosted, None) == "sk-user-openai-key-91c2"
        assert resolve_api_key(spec, "sk-flag") == "sk-flag"


def test_one_episode_at_a_time_per_tab_and_a_bound_in_all(room, room_images, tmp_path):
    release = threading.Event()

    def slow(body):
        release.wait(30)
        return reply("<answer>A</answer>")

    with ChatServer(responder=slow) as server:
        settings = AgentSettings(model=f"openai:scripted@{server.base_url}")
        viewer = Think3DViewer(room, port=free_port(), images=room_images, out=tmp_path,
                               agent_settings=settings)  # fmt: skip
        try:
            panels = [viewer.open_panel() for _ in range(3)]
            first = panels[0].ask("Where?", ["l", "r"])
            assert first is not None
            assert [panels[0].ask("Where?", ["l", "r"]) for _ in range(23)] == [None] * 23
            assert "running in this tab" in panels[0].status.content
            second = panels[1].ask("Where?", ["l", "r"])
            assert second is not None
            assert panels[2].ask("Where?", ["l", "r"]) is None  # the bound over all tabs
            assert "episodes are running" in panels[2].status.content
            release.set()
            first.join(60)
            second.join(60)
            assert len(server.requests) == 2
            assert panels[2].ask("Where?", ["l", "r"]) is not None  # free again
        finally:
            release.set()
            viewer.stop()


def test_the_first_frame_holds_every_viewpoint_of_the_episode(room):
    far = RenderArgs(camera=2, mode="global", azimuth=60.0, elevation=30.0)
    views = [EpisodeView(1, far, "Render 1")]
    center = tool_view_camera(RENDER_VIEW, room, far, 512).t
    plain_first = initial_camera(room)
    framed = initial_camera(room, include=[center], margin=0.1)
    for pose, inside in ((plain_first, False), (framed, True)):
        forward = pose.look_at - pose.position
        forward /= np.linalg.norm(forward)
        offset = center - pose.position
        depth = float(offset @ forward)
        lateral = float(np.linalg.norm(offset - depth * forward))
        within = depth > pose.near and np.arctan2(lateral, depth) < pose.fov / 2
        assert within == inside  # the case lay outside the documented first frame
    viewer = Think3DViewer(room, port=free_port(), views=views)
    try:
        assert np.allclose(viewer.initial.position, initial_camera(
            room, include=[center], margin=2 * viewer.size).position)  # fmt: skip
    finally:
        viewer.stop()


def test_headless_chromium_fetches_nothing_that_data_or_a_reply_names(room, tmp_path):
    import http.server
    import threading

    from .test_viewer import CHROMIUM, scene_drawn, screenshot

    if CHROMIUM is None:
        pytest.skip("Chromium is not installed (apt install chromium)")
    fetched: list[str] = []

    class Recorder(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # http.server's naming
            fetched.append(self.path)
            self.send_response(404)
            self.end_headers()

        def log_message(self, *args) -> None:
            pass

    trap = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Recorder)
    threading.Thread(target=trap.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{trap.server_address[1]}"
    from think3d.agent.episode import ModelStep
    from think3d.models.base import ModelReply

    viewer = Think3DViewer(room, port=free_port(), max_points=20_000,
                           title=f'<img src="{base}/title.png">')  # fmt: skip
    try:
        panel = viewer.open_panel()  # on the shared GUI: every tab shows it
        hostile = f'<img src="{base}/reply.png"> ![x]({base}/markdown.png)'
        panel._show_step(ModelStep(ModelReply(text=hostile), ()))
        screenshot(viewer.url, tmp_path / "shot.png", scene_drawn)
    finally:
        viewer.stop()
        trap.shutdown()
        trap.server_close()
    assert fetched == []
