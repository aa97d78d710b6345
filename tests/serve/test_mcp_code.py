"""run_python over MCP: a kernel per id, its state kept between calls, private by its
unguessable id, bounded in number, ended when the server stops."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from think3d.serve import mcp_tools
from think3d.serve.mcp_tools import SceneStore, build_mcp_server
from think3d.synthetic import demo_room

mcp = pytest.importorskip("mcp")
from mcp import Client  # noqa: E402


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("mcp-code")
    demo_room(64, 48).save(root / "room.npz")
    demo_room(48, 36).save(root / "other.npz")
    return root


def test_cells_keep_their_kernel_by_id(folder, monkeypatch):
    monkeypatch.setattr(mcp_tools, "MAX_KERNELS", 2)
    store = SceneStore(roots=[folder], code_sandbox="none")
    server = build_mcp_server(store, render_size=48)

    async def session():
        async with Client(server) as client:
            tools = {t.name: t for t in (await client.list_tools()).tools}
            room = (await client.call_tool("open_scene", {"path": "room.npz"})).structured_content
            other = (await client.call_tool("open_scene", {"path": "other.npz"})).structured_content
            first = await client.call_tool(
                "run_python", {"scene_id": room["scene_id"], "code": "x = 41\nx + 1"}
            )
            kernel = first.structured_content["kernel"]
            again = await client.call_tool(
                "run_python",
                {"scene_id": room["scene_id"], "kernel": kernel,
                 "code": "v = render_view(camera=1, mode='global', azimuth=0, elevation=30)\n"
                         "show(v['image'], 'a view')\nx"},
            )  # fmt: skip
            foreign = await client.call_tool(
                "run_python", {"scene_id": other["scene_id"], "kernel": kernel, "code": "x"}
            )
            guessed = await client.call_tool(
                "run_python", {"scene_id": room["scene_id"], "kernel": "0" * 32, "code": "x"}
            )
            await client.call_tool("run_python", {"scene_id": room["scene_id"], "code": "1"})
            full = await client.call_tool("run_python", {"scene_id": room["scene_id"], "code": "1"})
            return tools, first, again, foreign, guessed, full

    tools, first, again, foreign, guessed, full = asyncio.run(session())
    schema = tools["run_python"].input_schema
    assert schema["required"] == ["scene_id", "code"] and "kernel" in schema["properties"]
    assert first.content[0].text == "42" and len(first.structured_content["kernel"]) == 32
    kinds = [c.type for c in again.content]
    assert kinds == ["text", "image", "text"] and again.content[0].text == "41"
    assert again.content[2].text == "Render 1: shown by run_python: a view"
    assert foreign.is_error and "another scene_id" in foreign.content[0].text
    assert guessed.is_error and "not a kernel of this server" in guessed.content[0].text
    assert full.is_error and "2 kernels are in use" in full.content[0].text
    kernels = [entry.session.kernel for entry in store.kernels.values()]
    store.close_kernels()
    assert store.kernels == {} and all(k is None or k._process is None for k in kernels)
