"""`think3d mcp` driven by the SDK's own client: in process, over stdio and over HTTP."""

from __future__ import annotations

import asyncio
import base64
import io
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from think3d.errors import InvalidInputError
from think3d.serve.mcp_tools import SceneStore, build_mcp_server
from think3d.synthetic import demo_room

from ..recon.tiny_da3 import write_tiny
from ..test_cli import think3d

mcp = pytest.importorskip("mcp")
from mcp import Client, StdioServerParameters  # noqa: E402

POSE = {"camera": 2, "mode": "global", "azimuth": 45, "elevation": 30}


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("mcp")
    demo_room(96, 72).save(root / "room.npz")
    rng = np.random.default_rng(0)
    for k in range(3):
        Image.fromarray(rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)).save(root / f"v{k}.png")
    write_tiny(root / "da3.safetensors")
    return root


def pixels(content) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(content.data))).convert("RGB"))


def test_tools_schemas_renders_and_errors_in_process(folder: Path, tmp_path: Path):
    server = build_mcp_server(SceneStore(roots=[folder]))

    async def session():
        async with Client(server) as client:
            tools = {t.name: t for t in (await client.list_tools()).tools}
            opened = await client.call_tool("open_scene", {"path": "room.npz"})
            scene_id = opened.structured_content["scene_id"]
            rendered = await client.call_tool("render_view", {"scene_id": scene_id, **POSE})
            bad_camera = await client.call_tool(
                "render_view", {"scene_id": scene_id, **POSE, "camera": 9}
            )
            outside = await client.call_tool("open_scene", {"path": str(tmp_path / "x.npz")})
            unknown = await client.call_tool("scene_info", {"scene_id": "nope"})
            listed = await client.call_tool("list_scenes", {})
            return tools, opened, rendered, bad_camera, outside, unknown, listed

    tools, opened, rendered, bad_camera, outside, unknown, listed = asyncio.run(session())
    assert set(tools) == {
        "reconstruct", "open_scene", "render_view", "scene_info", "list_scenes",
        "camera_pose", "locate", "measure", "top_down_map", "run_python",
    }  # fmt: skip
    schema = tools["render_view"].input_schema
    assert schema["properties"]["camera"]["type"] == "integer"
    assert set(schema["required"]) == {"scene_id", "camera", "mode", "azimuth", "elevation"}
    assert "azimuth > 0" in tools["render_view"].description
    assert opened.structured_content["cameras"] == 4
    image, caption = rendered.content
    assert image.mime_type == "image/png"
    assert caption.text.startswith("Render 1: camera 2, global, azimuth 45°, elevation 30°")
    assert "camera=2 mode=global azimuth=45 elevation=30" in caption.text
    # The pixels are exactly what `think3d render` writes for the same arguments.
    cli = think3d(
        "render", str(folder / "room.npz"), "-o", str(tmp_path / "cli.png"),
        "--camera", "2", "--mode", "global", "--azimuth", "45", "--elevation", "30",
        cwd=tmp_path,
    )  # fmt: skip
    assert cli.returncode == 0, cli.stderr
    assert np.array_equal(
        pixels(image), np.asarray(Image.open(tmp_path / "cli.png").convert("RGB"))
    )
    assert bad_camera.is_error and "camera 9 does not exist" in bad_camera.content[0].text
    assert outside.is_error and "outside the allowed roots" in outside.content[0].text
    assert unknown.is_error and "unknown scene id" in unknown.content[0].text
    assert len(listed.structured_content["result"]) == 1


def test_reconstruct_over_stdio_with_progress(folder: Path, tmp_path: Path):
    env = {
        **os.environ,
        "THINK3D_DA3_WEIGHTS": str(folder / "da3.safetensors"),
        "THINK3D_CACHE_DIR": str(tmp_path / "cache"),
    }
    parameters = StdioServerParameters(
        command=sys.executable, args=["-m", "think3d", "mcp", "--root", str(folder)], env=env
    )
    progress: list[tuple[float, str | None]] = []

    async def on_progress(value, total, message):
        progress.append((value, message))

    async def session():
        async with Client(parameters) as client:
            made = await client.call_tool(
                "reconstruct",
                {"images": ["v0.png", "v1.png", "v2.png"], "backend": "da3"},
                progress_callback=on_progress,
            )
            again = await client.call_tool(
                "reconstruct", {"images": ["v0.png", "v1.png", "v2.png"], "backend": "da3"}
            )
            scene_id = made.structured_content["scene_id"]
            view = await client.call_tool(
                "render_view", {"scene_id": scene_id, **POSE, "camera": 1}
            )
            return made, again, view

    made, again, view = asyncio.run(session())
    assert not made.is_error, made.content
    assert made.structured_content["cameras"] == 3 and not made.structured_content["cache_hit"]
    assert again.structured_content["cache_hit"]
    assert again.structured_content["scene_id"] == made.structured_content["scene_id"]
    assert {message for _, message in progress} >= {"forward", "filter"}
    assert not view.is_error and view.content[0].mime_type == "image/png"


@pytest.mark.parametrize("token", [None, "s3cret-token"])
def test_streamable_http_on_loopback(folder: Path, token):
    from think3d.serve.mcp_tools import bearer_guard

    from .conftest import running

    app = build_mcp_server(SceneStore(roots=[folder])).streamable_http_app()
    if token:
        app = bearer_guard(app, token)

    async def session(url, headers):
        import httpx2 as httpx
        from mcp.client.streamable_http import streamable_http_client

        async with (
            httpx.AsyncClient(headers=headers) as http,
            Client(streamable_http_client(url, http_client=http)) as client,
        ):
            opened = await client.call_tool("open_scene", {"path": "room.npz"})
            scene_id = opened.structured_content["scene_id"]
            return await client.call_tool("render_view", {"scene_id": scene_id, **POSE})

    with running(app) as base:
        url = f"{base}/mcp"
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        rendered = asyncio.run(session(url, headers))
        if token:
            import httpx2 as httpx

            with httpx.Client() as http:
                refused = http.post(url, json={}, headers={"Authorization": "Bearer wrong"})
            assert refused.status_code == 401
    assert not rendered.is_error and rendered.content[0].mime_type == "image/png"


def test_the_http_command_refuses_to_bind_beyond_loopback_without_a_token(tmp_path):
    result = think3d("mcp", "--http", "--host", "0.0.0.0", cwd=tmp_path)
    assert result.returncode == 2 and "--token" in result.stderr


def test_a_blocking_call_never_freezes_the_other_clients(folder: Path, monkeypatch):
    """Building a backend (weights, perhaps the hub) blocks for seconds: in a worker thread,
    so another client's call is answered meanwhile."""
    import time

    store = SceneStore(roots=[folder])

    def slow_backend(options):
        time.sleep(3.0)
        raise InvalidInputError("no weights here")

    monkeypatch.setattr(store.backends, "get", slow_backend)
    server = build_mcp_server(store)

    async def session():
        async with Client(server) as slow, Client(server) as quick:
            waiting = asyncio.create_task(
                slow.call_tool("reconstruct", {"images": ["v0.png", "v1.png"]})
            )
            await asyncio.sleep(0.3)
            started = time.perf_counter()
            await quick.call_tool("list_scenes", {})
            answered = time.perf_counter() - started
            return answered, await waiting

    answered, failed = asyncio.run(session())
    assert answered < 1.5  # not behind the 3 s backend
    assert failed.is_error and "no weights here" in failed.content[0].text


def test_hostile_inputs_are_tool_errors_that_say_what_is_wrong(folder: Path, tmp_path: Path):
    import av

    root = tmp_path / "root"
    root.mkdir()
    (root / "a").symlink_to(root / "b")
    (root / "b").symlink_to(root / "a")
    # An audio-only "video".
    container = av.open(str(root / "audio.mp4"), "w")
    stream = container.add_stream("aac", rate=8000)
    frame = av.AudioFrame.from_ndarray(np.zeros((1, 1024), np.float32), format="fltp",
                                       layout="mono")  # fmt: skip
    frame.sample_rate = 8000
    for packet in [*stream.encode(frame), *stream.encode(None)]:
        container.mux(packet)
    container.close()
    # A scene file claiming 100,000 cameras.
    room = demo_room(32, 24).save(root / "room.npz")
    data = dict(np.load(room))
    for name in ("K", "c2w", "image_size"):
        data[name] = np.repeat(data[name][:1], 100_000, axis=0)
    np.savez_compressed(root / "many.npz", **data)
    Image.new("RGB", (8, 8)).save(root / "tiny.png")
    server = build_mcp_server(SceneStore(roots=[root]))

    async def session():
        async with Client(server) as client:
            calls = {
                "loop": ("open_scene", {"path": "a"}),
                "long": ("open_scene", {"path": "x" * 5000}),
                "audio": ("reconstruct", {"video": "audio.mp4"}),
                "cameras": ("open_scene", {"path": "many.npz"}),
                "images": ("reconstruct", {"images": ["tiny.png"] * 65}),
            }
            return {k: await client.call_tool(name, args) for k, (name, args) in calls.items()}

    results = asyncio.run(session())
    expected = {
        "loop": "not a usable path",
        "long": "longer than 255 bytes",
        "audio": "no video stream",
        "cameras": "MAX_SCENE_CAMERAS",
        "images": "at most 64 per call",
    }
    for key, phrase in expected.items():
        result = results[key]
        assert result.is_error and phrase in result.content[0].text, (key, result.content)
        assert len(result.content[0].text) < 600


def test_spatial_tools_give_the_agents_json_as_structured_content(folder: Path):
    from think3d.agent.toolset import PointBook, ToolSet
    from think3d.scene import load_scene
    from think3d.spatial import camera_pose

    server = build_mcp_server(SceneStore(roots=[folder]), render_size=128)
    room = load_scene(folder / "room.npz")

    async def session():
        async with Client(server) as client:
            tools = {t.name: t for t in (await client.list_tools()).tools}
            scene_id = await client.call_tool("open_scene", {"path": "room.npz"})
            scene_id = scene_id.structured_content["scene_id"]
            results = {}
            for name, arguments in (
                ("camera_pose", {"camera": 2}),
                ("locate", {"camera": 1, "box": [400, 400, 600, 700], "label": "table"}),
                ("locate", {"camera": 1, "x": 500, "y": 2}),
                ("measure", {"a": "camera 2", "b": "table", "facing": "camera 1"}),
                ("measure", {"a": "P9", "b": "camera 1"}),
                ("top_down_map", {}),
                ("camera_pose", {"camera": 9}),
            ):
                results.setdefault(name, []).append(
                    await client.call_tool(name, {"scene_id": scene_id, **arguments})
                )
            # A second locate on the same scene id: the points persist across calls.
            again = await client.call_tool(
                "locate", {"scene_id": scene_id, "camera": 2, "x": 500, "y": 600}
            )
            return tools, results, again

    tools, results, again = asyncio.run(session())
    assert "0 to 1000" in tools["locate"].description
    assert "scene_id" in tools["measure"].input_schema["required"]
    # The agent's own execution gives the same JSON (the trajectory's) for the same calls.
    expected = ToolSet.parse("spatial")
    points = PointBook()
    pose = results["camera_pose"][0]
    assert pose.structured_content == camera_pose(room, 2, 1).to_json()
    assert pose.content[0].text == camera_pose(room, 2, 1).sentence()
    located, background = results["locate"]
    table = expected.execute(
        room, expected.validate("locate", {"camera": 1, "box": [400, 400, 600, 700],
                                           "label": "table"}, 4), points, render_number=1,
    )  # fmt: skip
    assert located.structured_content == table.data and located.content[0].text == table.text
    assert background.is_error and "no surface" in background.content[0].text
    measured, unknown = results["measure"]
    assert measured.structured_content["from"] == "camera 2"
    assert measured.structured_content["to"] == "P1" and not measured.is_error
    assert unknown.is_error and "unknown place 'P9'" in unknown.content[0].text
    (drawn,) = results["top_down_map"]
    assert drawn.content[0].mime_type == "image/png" and pixels(drawn.content[0]).shape == (
        128, 128, 3,
    )  # fmt: skip
    assert set(drawn.structured_content) == {"units_per_pixel", "orientation"}
    assert results["camera_pose"][1].is_error
    assert "camera 9 does not exist" in results["camera_pose"][1].content[0].text
    assert again.structured_content["point"] == "P2"


def test_the_agent_tools_advertise_the_agents_schemas_and_speak_its_errors(folder: Path):
    from think3d.agent.tools import RENDER_VIEW
    from think3d.agent.toolset import TOOL_SETS, ToolSet

    server = build_mcp_server(SceneStore(roots=[folder]))

    async def session():
        async with Client(server) as client:
            tools = {t.name: t for t in (await client.list_tools()).tools}
            scene_id = await client.call_tool("open_scene", {"path": "room.npz"})
            scene_id = scene_id.structured_content["scene_id"]
            calls = {
                "camera": {"scene_id": scene_id, **POSE, "camera": 9},
                "mode": {"scene_id": scene_id, **POSE, "mode": "orbit"},
                "missing": {"scene_id": scene_id, "camera": 1},
                "scene": {"scene_id": 7, **POSE},
            }
            errors = {k: await client.call_tool("render_view", v) for k, v in calls.items()}
            frames = await client.call_tool("reconstruct", {"images": ["v0.png"], "frames": "x"})
            return tools, errors, frames

    tools, errors, frames = asyncio.run(session())
    # One definition: the agent's argument schema, for any scene, plus the scene id.
    schema = dict(tools["render_view"].input_schema)
    assert schema.pop("required") == ["scene_id", "camera", "mode", "azimuth", "elevation"]
    properties = dict(schema.pop("properties"))
    assert properties.pop("scene_id")["type"] == "string"
    agent = RENDER_VIEW.parameters(None)
    assert properties == agent["properties"] and schema == {
        k: v for k, v in agent.items() if k not in ("properties", "required")
    }
    assert (
        properties["mode"]["enum"] == ["global", "ego"] and schema["additionalProperties"] is False
    )
    spatial = ToolSet(TOOL_SETS["spatial"])
    for name in ("camera_pose", "locate", "measure", "top_down_map"):
        advertised = tools[name].input_schema
        assert {k: v for k, v in advertised["properties"].items() if k != "scene_id"} == (
            spatial.parameters(name, None)["properties"]
        )
    # The agent's one-line texts: no "Error executing tool" prefix, no pydantic dump.
    assert errors["camera"].content[0].text == (
        "Error: camera 9 does not exist; cameras are numbered 1 to 4 (one per input image)."
    )
    assert errors["mode"].content[0].text.startswith("Error: mode must be 'global' or 'ego'")
    assert errors["missing"].content[0].text.startswith("Error: missing argument(s) mode")
    assert errors["scene"].content[0].text.startswith("Error: scene_id must be the text")
    text = frames.content[0].text
    assert frames.is_error and text == (
        "Error: invalid argument(s) frames; see the tool's input schema."
    )
    for result in (*errors.values(), frames):
        assert "Error executing tool" not in result.content[0].text
        assert "pydantic" not in result.content[0].text


def test_a_second_mcp_process_renders_a_scene_the_first_opened(folder: Path, tmp_path: Path):
    env = {**os.environ, "THINK3D_CACHE_DIR": str(tmp_path / "cache")}
    parameters = StdioServerParameters(
        command=sys.executable, args=["-m", "think3d", "mcp", "--root", str(folder)], env=env
    )

    async def first():
        async with Client(parameters) as client:  # one process: open, then it exits
            opened = await client.call_tool("open_scene", {"path": "room.npz"})
            return opened.structured_content["scene_id"]

    async def second(scene_id):
        async with Client(parameters) as client:  # a fresh process, nothing in memory
            listed = await client.call_tool("list_scenes", {})
            view = await client.call_tool("render_view", {"scene_id": scene_id, **POSE})
            info = await client.call_tool("scene_info", {"scene_id": scene_id})
            return listed, view, info

    scene_id = asyncio.run(first())
    listed, view, info = asyncio.run(second(scene_id))
    assert {"scene_id": scene_id, "cached": True} in listed.structured_content["result"]
    assert not view.is_error and view.content[0].mime_type == "image/png"
    assert info.structured_content["cameras"] == 4
