"""Everything think3d writes for fixed inputs, so that a refactoring can be checked byte for byte.

Run: ``.venv/bin/python bench/same_outputs.py OUT`` on two commits (for the older one, put its
``src`` first on ``PYTHONPATH``) and ``diff -r`` the two folders. A deterministic loopback model
server (its replies are a function of the request alone) drives the agent on the demo room with
every tool set and both protocols, valid and invalid calls alike; then the RL environment and
the MCP server get the same calls, and every tool's schema, docstring and the system prompts of
every tool variant are written out. Only what differs between two runs of the same commit is
normalised: durations (``seconds``) and the server's call ids.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import asyncio  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.chat_server import ChatServer, reply  # noqa: E402

from think3d.synthetic import demo_room  # noqa: E402

RENDER = {"camera": 2, "mode": "global", "azimuth": 45, "elevation": 30}
CALLS: list[tuple[str, Any]] = [
    ("render_view", RENDER),
    ("render_view", {"camera": 9, "mode": "global", "azimuth": 0, "elevation": 0}),
    ("render_view", '{"camera": 1, "mode": "EGO ", "azimuth": "30", "elevation": 5'),
    ("render_view", {"camera": 1, "mode": "ego", "azimuth": 400, "elevation": 0}),
    ("render_view", {"camera": 1, "mode": "ego", "azimuth": 0}),
    ("render_view", {"camera": 1, "mode": "ego", "azimuth": 0, "elevation": 0, "zoom": 2}),
    ("fly", {}),
    ("camera_pose", {"camera": 2}),
    ("camera_pose", {"camera": "3", "relative_to": 2.0}),
    ("camera_pose", {"camera": 0}),
    ("locate", {"camera": 1, "x": 500, "y": 2}),
    ("locate", {"camera": 1, "box": [400, 400, 600, 700], "label": "table"}),
    ("locate", {"camera": 2, "x": 500, "y": 600}),
    ("locate", {"camera": 1, "x": 500, "y": 600, "box": [1, 2, 3, 4]}),
    ("locate", {"camera": 1, "box": [1, 2, 3]}),
    ("locate", {"camera": 1, "x": 1500, "y": 10}),
    ("measure", {"a": "P1", "b": "camera 2"}),
    ("measure", {"a": "table", "b": "P2", "facing": "camera 3"}),
    ("measure", {"a": "P1", "b": "P2", "facing": "P1"}),
    ("measure", {"a": "P9", "b": "camera 1"}),
    ("measure", {"a": "", "b": "camera 1"}),
    ("top_down_map", {}),
    ("top_down_map", {"extra": 1}),
    ("render_view", {"camera": 3, "mode": "ego", "azimuth": -30, "elevation": 10}),
    ("render_view", {"camera": 1, "mode": "global", "azimuth": 90, "elevation": 60}),
]


def normalised(value: Any) -> Any:
    """``value`` with what changes between two runs of one commit replaced."""
    if isinstance(value, dict):
        return {
            key: "<seconds>" if key in ("seconds", "latency_s") else normalised(item)
            for key, item in value.items()
        }
    if isinstance(value, list):
        return [normalised(item) for item in value]
    if isinstance(value, str):
        value = re.sub(r"call_\d+_\d+", "call_<id>", value)
        return re.sub(r"127\.0\.0\.1:\d+", "127.0.0.1:<port>", value)
    return value


def digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


def write(path: Path, value: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(normalised(value), indent=1, sort_keys=True, default=str) + "\n")


def responder(body: dict[str, Any]) -> Any:
    """The next call of :data:`CALLS` after as many tool results as the request holds (native:
    ``tool`` messages; text: ``<tool_response>`` blocks), then an answer."""
    done = sum(1 for m in body["messages"] if m["role"] == "tool")
    done += sum(
        json.dumps(m.get("content")).count("<tool_response>")
        for m in body["messages"]
        if m["role"] == "user"
    )
    if done >= len(CALLS) or (not body.get("tools") and "tool_call" not in json.dumps(body)):
        return reply("I have seen enough. <answer>B</answer>")
    name, arguments = CALLS[done]
    if body.get("tools"):
        return reply("Looking.", [{"name": name, "arguments": arguments}])
    text = arguments if isinstance(arguments, str) else json.dumps(arguments)
    return reply(f'Looking. <tool_call>{{"name": "{name}", "arguments": {text}}}</tool_call>')


def agent_episodes(out: Path, temp: Path, room: Any, images: list[np.ndarray]) -> None:
    import openai

    from think3d.agent import SceneSource, Task, Think3DAgent
    from think3d.agent.build import build_tool
    from think3d.agent.toolset import ToolSet
    from think3d.models.openai_chat import OpenAIChatModel

    task = Task.from_images(
        images, "Is the red cube left or right of camera 1?", {"A": "left", "B": "right"}, id="t1"
    )
    runs = [
        ("spatial-native", "spatial", "native", None, 12),
        ("spatial-text", "spatial", "text", None, 12),
        ("think3d-native", "think3d", "native", None, 3),
        ("think3d-text-paper", "think3d", "text", "paper", 3),
        ("row1-native", "think3d", "native", "row1", 3),
    ]
    with ChatServer(responder=responder) as server:
        for label, tools, protocol, variant, renders in runs:
            client = openai.OpenAI(api_key="same-outputs", base_url=server.base_url, max_retries=0)
            tool = build_tool(
                "table3-row1" if variant == "row1" else None,
                "paper" if variant == "paper" else "ours",
            )
            agent = Think3DAgent(
                OpenAIChatModel(client, "scripted"),
                max_renders=renders,
                protocol=protocol,
                tool=tool,
                tools=ToolSet.parse(tools).names,
                max_tool_calls=30,
            )
            episode = agent.run(task, SceneSource.fixed(room))
            folder = temp / "episodes" / label
            episode.save(folder)
            for file in sorted(folder.rglob("*")):
                if file.suffix == ".json":
                    write(out / "episodes" / label / file.name, json.loads(file.read_text()))
                elif file.is_file():
                    target = out / "episodes" / label / (file.name + ".sha")
                    target.parent.mkdir(parents=True, exist_ok=True)
                    target.write_text(digest(file.read_bytes()))
        write(out / "requests.json", [r["messages"][0] for r in server.requests[:12]])
        write(out / "request_tools.json", [r.get("tools") for r in server.requests[:12]])


def rl_environment(out: Path, room_path: str) -> None:
    from think3d.agent.toolset import ToolSet
    from think3d.rl.environment import environment_class

    cls = environment_class(ToolSet.parse("spatial"), 30)
    env = cls(max_renders=4, render_size=96)
    env.reset(scene=room_path)
    observations = []
    for name, arguments in CALLS:
        method = getattr(env, name, None)
        if method is None or isinstance(arguments, str):
            continue
        try:
            result = method(**arguments)
        except TypeError as exc:  # TRL passes the model's keywords as they are
            result = f"TypeError: {exc}"
        if isinstance(result, list):
            result = [
                digest(np.asarray(part["image"]).tobytes()) if part["type"] == "image" else part
                for part in result
            ]
        observations.append(result)
    docs = {name: getattr(cls, name).__doc__ for name in ToolSet.parse("spatial").names}
    write(out / "rl.json", {"observations": observations, "log": env.log, "docs": docs})


def mcp_calls(out: Path, folder: Path) -> None:
    from mcp import Client

    from think3d.serve.mcp_tools import SceneStore, build_mcp_server

    server = build_mcp_server(SceneStore(roots=[folder]), render_size=96)

    async def session() -> dict[str, Any]:
        async with Client(server) as client:
            tools = {
                t.name: {"schema": t.input_schema, "description": t.description}
                for t in (await client.list_tools()).tools
            }
            opened = await client.call_tool("open_scene", {"path": "room.npz"})
            scene_id = opened.structured_content["scene_id"]
            results = []
            for name, arguments in [*CALLS, ("render_view", {"camera": 1})]:
                if isinstance(arguments, str):
                    continue
                called = await client.call_tool(name, {"scene_id": scene_id, **arguments})
                results.append(
                    {
                        "error": called.is_error,
                        "content": [
                            c.text if c.type == "text" else digest(c.data.encode())
                            for c in called.content
                        ],
                        "structured": called.structured_content,
                    }
                )
            return {"tools": tools, "results": results}

    write(out / "mcp.json", asyncio.run(session()))


def tool_texts(out: Path) -> None:
    from think3d.agent.build import build_tool
    from think3d.agent.protocols import system_prompt
    from think3d.agent.tool import ABLATIONS, VIEW_PRESETS
    from think3d.agent.toolset import TOOL_NAMES, ToolSet

    texts: dict[str, Any] = {}
    for ablation in (None, *ABLATIONS):
        for preset in VIEW_PRESETS:
            tool = build_tool(ablation, preset)
            for tools in ("think3d", "spatial", "render_view,locate"):
                toolset = ToolSet.parse(tools, tool)
                for text in (False, True):
                    key = f"{ablation}/{preset}/{tools}/{'text' if text else 'native'}"
                    texts[key] = system_prompt(toolset, 3, 3, text_protocol=text)
                texts[f"{ablation}/{preset}/{tools}/schemas"] = toolset.openai_schemas(3)
    spatial = ToolSet.parse("spatial")
    texts["docstrings"] = {name: spatial.docstring(name) for name in TOOL_NAMES}
    texts["parameters"] = {name: spatial.parameters(name, None) for name in TOOL_NAMES}
    write(out / "tools.json", texts)


def cli_runs(out: Path, temp: Path) -> None:
    """``think3d eval`` (MindCube and BLINK with the spatial tools, the tiny Pi3 on CPU), then
    ``report`` and ``score`` of what it wrote."""
    import subprocess

    from safetensors.torch import save_file
    from tests.bench.fixtures import blink_folder, mindcube_folder
    from tests.recon.conftest import pinhole_like_network

    weights = temp / "pinhole.safetensors"
    network = pinhole_like_network()
    save_file({k: v.contiguous() for k, v in network.state_dict().items()}, str(weights))
    data = {
        "mindcube": mindcube_folder(temp / "mindcube", per_setting=2),
        "blink": blink_folder(temp / "blink", count=3),
    }
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    think3d = [sys.executable, "-m", "think3d"]
    with ChatServer(responder=responder) as server:
        for benchmark, folder in data.items():
            run = temp / "runs" / benchmark
            command = [
                *think3d, "eval", "--benchmark", benchmark, "--data-dir", str(folder),
                "--model", f"openai:scripted@{server.base_url}", "--out", str(run),
                "--weights", str(weights), "--device", "cpu", "--tools", "spatial",
                "--max-renders", "4", "--max-tool-calls", "30", "--limit", "3",
            ]  # fmt: skip
            done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
            if done.returncode != 0:
                raise SystemExit(f"eval {benchmark} failed:\n{done.stderr[-3000:]}")
            rows = [json.loads(line) for line in (run / "results.jsonl").read_text().splitlines()]
            write(out / "eval" / benchmark / "results.json", sorted(rows, key=lambda r: r["id"]))
            for trajectory in sorted(run.rglob("trajectory.json")):
                name = trajectory.parent.relative_to(run).as_posix().replace("/", "_")
                write(out / "eval" / benchmark / f"{name}.json", json.loads(trajectory.read_text()))
            reported = subprocess.run(
                [*think3d, "report", str(run), "--out", str(temp / "report" / benchmark)],
                env=env, capture_output=True, text=True, timeout=300,
            )  # fmt: skip
            # The efficiency table's seconds differ between runs of one commit.
            tables, _, efficiency = reported.stdout.partition("## Tool use and efficiency")
            efficiency = re.sub(r"\d+\.\d+", "<n>", efficiency)
            (out / "eval" / benchmark / "report.txt").write_text(
                f"{reported.returncode}\n{tables}{efficiency}".replace(str(temp), "<temp>")
            )
            predictions = temp / f"{benchmark}_predictions.jsonl"
            predictions.write_text(
                "".join(
                    json.dumps({"id": r["id"], "output": f"<answer>{r['answer']}</answer> C"})
                    + "\n"
                    for r in rows
                )
            )
            scored = subprocess.run(
                [*think3d, "score", str(predictions), "--benchmark", benchmark,
                 "--data-dir", str(folder)],
                env=env, capture_output=True, text=True, timeout=300,
            )  # fmt: skip
            (out / "eval" / benchmark / "score.txt").write_text(
                f"{scored.returncode}\n{scored.stdout.replace(str(temp), '<temp>')}"
            )


def main(out: Path) -> None:
    from think3d.render import RenderOptions, render_points

    room = demo_room(160, 120)
    images = [
        render_points(
            room.points, room.colors, camera.resized(160, 120), render_options=RenderOptions()
        ).image
        for camera in room.cameras
    ]
    with tempfile.TemporaryDirectory() as temp:
        os.environ["THINK3D_CACHE_DIR"] = str(Path(temp) / "cache")
        room_path = str(room.save(Path(temp) / "room.npz"))
        tool_texts(out)
        agent_episodes(out, Path(temp), room, images)
        rl_environment(out, room_path)
        mcp_calls(out, Path(temp))
        cli_runs(out, Path(temp))
    print(f"wrote {sum(1 for f in out.rglob('*') if f.is_file())} files to {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="same-outputs-")))
