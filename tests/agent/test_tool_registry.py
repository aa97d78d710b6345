"""A tool is one object: registered once, it is offered, checked, run, budgeted and exposed to
RL and MCP with no other change (the recipe of docs/architecture.md)."""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any

import pytest

from think3d.agent.tools import TOOLS, Parameter, ToolContext, ToolError, ToolOutput
from think3d.agent.tools.base import check_camera, docstring, json_parameters
from think3d.agent.toolset import ToolBudget, ToolSession, ToolSet
from think3d.errors import InvalidInputError
from think3d.synthetic import demo_room


@dataclass(frozen=True)
class HeightArgs:
    camera: int
    unit: str


@dataclass(frozen=True)
class HeightTool:
    """A text tool written only against the protocol: the height of a camera."""

    name: str = "camera_height"
    draws_image = False
    nulls_are_values = False
    fails_on_bad_scene = False
    args_type = HeightArgs
    description = "How high input camera `camera` stands above camera 1."
    prompt_line = "camera_height(camera, unit): how high a camera stands above camera 1."

    def signature(self) -> tuple[Parameter, ...]:
        return (
            Parameter("camera", "integer", "The camera", camera=True),
            Parameter(
                "unit", "string", "Units.", required=False, default="scene",
                schema={"enum": ["scene", "fail"]},
            ),
        )  # fmt: skip

    def allowed(self, num_cameras: int) -> str:
        return "call camera_height with camera"

    def validate(self, arguments: dict[str, Any], num_cameras: int) -> HeightArgs | ToolError:
        camera = check_camera(arguments["camera"], num_cameras)
        if isinstance(camera, ToolError):
            return camera
        return HeightArgs(camera, str(arguments.get("unit", "scene")))

    def execute(self, args: HeightArgs, context: ToolContext) -> ToolOutput:
        if args.unit == "fail":
            raise InvalidInputError("camera_height: no such unit")
        up = float(context.scene.camera(args.camera).c2w[1, 3])
        data = {"camera": args.camera, "height": up}
        return ToolOutput(self.name, f"Camera {args.camera} is at {up:.2f}.", args, data=data)


@pytest.fixture
def registered(monkeypatch):
    tool = HeightTool()
    monkeypatch.setitem(TOOLS, tool.name, tool)
    return tool


def test_a_registered_tool_is_offered_with_its_schema_prompt_and_docstring(registered):
    tools = ToolSet.parse("render_view,camera_height")
    assert tools.names == ("render_view", "camera_height")
    schema = tools.openai_schemas(3)[1]["function"]
    assert schema["name"] == "camera_height"
    assert schema["parameters"]["properties"]["camera"]["maximum"] == 3
    assert schema["parameters"]["required"] == ["camera"]
    assert tools.prompt_lines() == [registered.prompt_line]
    assert "camera: The camera: the number of an input image, 1 to the number of input" in (
        docstring(registered)
    )
    assert json_parameters(registered, None)["properties"]["camera"] == {
        "type": "integer",
        "minimum": 1,
        "description": "The camera: the number of an input image, from 1.",
    }


def test_every_call_takes_the_one_path(registered):
    room = demo_room(48, 36)
    tools = ToolSet.parse("render_view,camera_height")
    session = ToolSession(budget=ToolBudget(max_renders=1, max_tool_calls=1), size=32)
    loads: list[int] = []

    def scene():
        loads.append(1)
        return room

    def call(arguments: object):
        return tools.call("camera_height", arguments, session, num_cameras=4, scene=scene)

    wrong = call({"camera": 9})
    assert wrong.status == "invalid" and "camera 9 does not exist" in wrong.text
    assert call({"camera": 2, "zoom": 1}).text.startswith("Error: unknown argument(s) zoom")
    assert loads == []  # a call that fails its checks never loads (or reconstructs) the scene
    failed = call({"camera": 2, "unit": "fail"})
    assert failed.status == "failed" and failed.text == "Error: camera_height: no such unit"
    assert isinstance(failed.failure, InvalidInputError)
    done = call('{"camera": "2"}')
    assert done.status == "ok" and done.output is not None
    assert done.output.data == {"camera": 2, "height": float(room.camera(2).c2w[1, 3])}
    assert session.budget is not None and session.budget.tool_calls == 1
    refused = call({"camera": 2})
    assert refused.status == "refused" and "budget of 1 geometry tool call is used" in refused.text
    rendered = tools.call(
        "render_view",
        {"camera": 1, "mode": "global", "azimuth": 0, "elevation": 0},
        session,
        num_cameras=4,
        scene=scene,
    )
    assert rendered.status == "ok" and rendered.render_number == 1 and session.images == 1
    assert rendered.text.startswith("Render 1: camera 1, global")
    assert "answer" in rendered.text.splitlines()[-1].lower()  # the K-th render: answer now


def test_rl_and_mcp_get_the_tools_typed_signature(registered, tmp_path):
    from think3d.rl.environment import environment_class

    cls = environment_class(ToolSet.parse("camera_height"), max_tool_calls=2)
    signature = inspect.signature(cls.camera_height)
    assert str(signature).startswith("(self, camera: int, unit: str = 'scene')")
    env = cls(max_renders=1, render_size=32)
    env.reset(scene=str(demo_room(48, 36).save(tmp_path / "room.npz")))
    assert env.camera_height(camera=2).startswith("Camera 2 is at ")
    assert env.log[-1]["arguments"] == {"camera": 2, "unit": "scene"}
    with pytest.raises(TypeError, match=r"Think3DEnv.camera_height\(\) .*zoom"):
        env.camera_height(camera=2, zoom=3)

    mcp_tools = pytest.importorskip("think3d.serve.mcp_tools")
    calls = []

    async def record(scene_id, name, arguments):
        calls.append((scene_id, name, arguments))

    function = mcp_tools.mcp_function(registered, record)
    assert list(inspect.signature(function).parameters) == ["scene_id", "camera", "unit"]
    import asyncio

    asyncio.run(function(scene_id="s", camera=2))
    assert calls == [("s", "camera_height", {"camera": 2})]
