"""MCP render round trip and `think3d serve` overhead, each against a baseline in the same run.

Run: ``.venv/bin/python bench/serving.py``.

* MCP: ``render_view`` through the SDK's client (in process: the protocol, validation, PNG
  encoding, base64) on a scene of about 1M points, against calling the renderer and the PNG
  encoder directly.
* serve: a request to ``think3d serve`` (four 320x240 images; the backend answers at once
  without a tool call, so no reconstruction happens), against the same messages sent straight to
  the backend; at concurrency 1 and 16. The difference is what the endpoint adds per request.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import asyncio  # noqa: E402
import base64  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ThreadPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import openai  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.chat_server import ChatServer, reply  # noqa: E402
from tests.serve.conftest import running  # noqa: E402

from think3d.agent import Think3DAgent  # noqa: E402
from think3d.agent.tools import RENDER_SIZE, RENDER_VIEW, render_tool_view, validate_arguments  # noqa: E402
from think3d.images import encode_image  # noqa: E402
from think3d.models.openai_chat import OpenAIChatModel  # noqa: E402
from think3d.models.retry import RetryPolicy  # noqa: E402
from think3d.recon import BackendOptions, create_backend  # noqa: E402
from think3d.serve.chat_endpoint import ServeSettings, build_app  # noqa: E402
from think3d.serve.mcp_tools import SceneStore, build_mcp_server  # noqa: E402
from think3d.synthetic import demo_room  # noqa: E402

POSE = {"camera": 2, "mode": "global", "azimuth": 45.0, "elevation": 30.0}


def bench_mcp(repeats: int = 15) -> None:
    from mcp import Client

    folder = Path(tempfile.mkdtemp())
    room = demo_room(620, 465)  # about 1M points
    room.save(folder / "room.npz")
    args = validate_arguments(POSE, room.num_cameras)

    def direct() -> None:
        result, _ = render_tool_view(RENDER_VIEW, room, args, 1, RENDER_SIZE)
        encode_image(result.image, "png")

    direct()
    baseline = []
    for _ in range(repeats):
        started = time.perf_counter()
        direct()
        baseline.append(time.perf_counter() - started)

    async def session() -> list[float]:
        server = build_mcp_server(SceneStore(roots=[folder]))
        async with Client(server) as client:
            opened = await client.call_tool("open_scene", {"path": "room.npz"})
            scene_id = opened.structured_content["scene_id"]
            await client.call_tool("render_view", {"scene_id": scene_id, **POSE})
            times = []
            for _ in range(repeats):
                started = time.perf_counter()
                await client.call_tool("render_view", {"scene_id": scene_id, **POSE})
                times.append(time.perf_counter() - started)
            return times

    times = asyncio.run(session())
    ours, base = statistics.median(times) * 1e3, statistics.median(baseline) * 1e3
    print(
        f"MCP render_view round trip, {room.num_points:,} points, {RENDER_SIZE} px: {ours:.1f} ms"
    )
    print(f"  render + PNG alone {base:.1f} ms: ratio {ours / base:.2f}x, +{ours - base:.1f} ms")


def bench_serve(requests: int = 32) -> None:
    from think3d.render import RenderOptions, render_points

    room = demo_room(320, 240)
    images = [
        render_points(room.points, room.colors, c, render_options=RenderOptions(splat=1)).image
        for c in room.cameras
    ]
    parts = [{"type": "text", "text": "Where is the red cube? (A) left (B) right"}]
    parts += [
        {
            "type": "image_url",
            "image_url": {
                "url": "data:image/png;base64," + base64.b64encode(encode_image(i, "png")).decode()
            },
        }
        for i in images
    ]
    messages = [{"role": "user", "content": parts}]
    with ChatServer(responder=lambda body: reply("<answer>B</answer>")) as backend:
        model = OpenAIChatModel(
            openai.OpenAI(api_key="x", base_url=backend.base_url, max_retries=0),
            "scripted",
            retry=RetryPolicy(max_attempts=1),
        )
        # The backend answers at once, so nothing is reconstructed: COLMAP (no weights) stands by.
        agent = Think3DAgent(model, reconstructor=create_backend(BackendOptions("colmap")))
        settings = ServeSettings(
            name="think3d/scripted", out=Path(tempfile.mkdtemp()), concurrency=16
        )
        with running(build_app(agent, settings)) as url:
            served = openai.OpenAI(api_key="x", base_url=f"{url}/v1", max_retries=0)
            direct = openai.OpenAI(api_key="x", base_url=backend.base_url, max_retries=0)
            for concurrency in (1, 16):
                for label, client, name in (
                    ("backend alone", direct, "scripted"),
                    ("think3d serve", served, "think3d/scripted"),
                ):

                    def one(_: int, client=client, name=name) -> float:
                        started = time.perf_counter()
                        client.chat.completions.create(model=name, messages=messages)
                        return time.perf_counter() - started

                    one(0)
                    with ThreadPoolExecutor(concurrency) as pool:
                        started = time.perf_counter()
                        latencies = list(pool.map(one, range(requests)))
                        wall = time.perf_counter() - started
                    median = statistics.median(latencies) * 1e3
                    rate = requests / wall
                    line = f"concurrency {concurrency:>2}: {label} {median:7.1f} ms ({rate:5.1f}/s)"
                    if label == "backend alone":
                        base = median
                    else:
                        line += f": {median - base:+.1f} ms, ratio {median / base:.2f}x"
                    print(line)


if __name__ == "__main__":
    bench_mcp()
    bench_serve()
