"""The spatial tools through the real loop on a loopback server, in both protocols: each
call's sentence reaches the model, its JSON object the trajectory, named points persist, and
the model's mistakes stay error observations."""

from __future__ import annotations

import json

import numpy as np
import pytest

from think3d.agent import Think3DAgent
from think3d.agent.toolset import ToolSet
from think3d.spatial import GROUNDING_SCALE, Place, camera_pose, locate, measure

from ..chat_server import ChatServer, reply
from .conftest import make_model

SPATIAL = ToolSet.parse("spatial").names


def grounding(scene, camera: int, point) -> tuple[float, float]:
    """The 0-1000 coordinates of a world point in input image ``camera``."""
    cam = scene.camera(camera)
    (u, v), _ = (value[0] for value in cam.project(np.array([point], dtype=np.float64)))
    return (
        (float(u) + 0.5) / cam.width * GROUNDING_SCALE,
        (float(v) + 0.5) / cam.height * GROUNDING_SCALE,
    )


GREEN_FRONT = (0.0, 0.25, 3.85)  # the centre of the green cube's face towards camera 1


def images_of(message) -> int:
    return sum(part["type"] == "image_url" for part in message["content"])


def native(name, arguments):
    return {"name": name, "arguments": arguments}


def text_call(name, arguments) -> str:
    return f"<tool_call>{json.dumps({'name': name, 'arguments': arguments})}</tool_call>"


def script_calls(room):
    x, y = grounding(room, 1, GREEN_FRONT)
    return [
        ("camera_pose", {"camera": 2, "relative_to": 1}),
        ("locate", {"camera": 1, "x": x, "y": y, "label": "green cube"}),
        ("locate", {"camera": 1, "x": 500, "y": 2}),  # the open top of the room: background
        ("measure", {"a": "camera 2", "b": "green cube", "facing": "P1"}),
        ("measure", {"a": "P7", "b": "camera 1"}),  # no such point
        ("top_down_map", {}),
    ]


@pytest.mark.parametrize("protocol", ["native", "text"])
def test_every_spatial_tool_through_the_loop(room, task, scene_source, tmp_path, protocol):
    calls = script_calls(room)
    if protocol == "native":
        script = [reply("Let me measure.", [native(n, a) for n, a in calls])]
    else:
        script = [reply("Let me measure.\n" + "\n".join(text_call(n, a) for n, a in calls))]
    script.append(reply("Right of camera 1. <answer>B</answer>"))
    with ChatServer(script) as server:
        agent = Think3DAgent(make_model(server), protocol=protocol, tools=SPATIAL)
        episode = agent.run(task, scene_source)
    assert episode.status == "answered" and episode.answer.choice == "B"
    first, second = server.requests
    if protocol == "native":
        assert [t["function"]["name"] for t in first["tools"]] == list(SPATIAL)
    else:
        system = first["messages"][0]["content"]
        assert all(f'"name": "{name}"' in system for name in SPATIAL)
        assert "tools" not in first
    assert "0 to 1000 of its width and height" in first["messages"][0]["content"]
    observations = [s for s in episode.steps if type(s).__name__ == "ObservationStep"]
    assert [o.tool for o in observations] == [name for name, _ in calls]
    pose, point, background, measured, unknown, drawn = observations
    # The JSON objects: exactly the tool's fields, equal to the geometry computed directly.
    assert pose.data == camera_pose(room, 2, 1).to_json()
    expected_point = locate(room, 1, x=calls[1][1]["x"], y=calls[1][1]["y"], label="green cube")
    assert point.data == expected_point.to_json() and point.data["point"] == "P1"
    assert np.allclose(point.data["position_world"], GREEN_FRONT, atol=0.01 * room.radius)
    assert background.error and "no surface" in background.text and background.data is None
    expected = measure(
        room, Place.of_camera(room, 2), Place.of_point(expected_point),
        Place.of_point(expected_point),
    )  # fmt: skip
    assert measured.data == expected.to_json()
    assert measured.data["angle"] == pytest.approx(0.0, abs=1e-6)  # facing what it measures
    assert (
        unknown.error and "unknown place 'P7'" in unknown.text and "P1 (green cube)" in unknown.text
    )
    assert drawn.image is not None and drawn.render_number == 1
    assert set(drawn.data) == {"units_per_pixel", "orientation"}
    assert len(episode.renders) == 1  # the map is an image: it counts against K
    # The model read each sentence (native: tool messages; text: one <tool_response> each).
    sent = json.dumps(second, ensure_ascii=False)
    assert pose.text in sent or json.dumps(pose.text, ensure_ascii=False)[1:-1] in sent
    if protocol == "text":
        user = second["messages"][-1]
        joined = "".join(p["text"] for p in user["content"] if p["type"] == "text")
        assert joined.count("<tool_response>") == len(calls)
        assert f"<tool_response>\n{pose.text}\n</tool_response>" in joined
        assert images_of(user) == 1  # the map, inside its own <tool_response>
    else:
        tools = [m for m in second["messages"] if m["role"] == "tool"]
        assert [m["content"] for m in tools] == [o.text for o in observations]
    # The trajectory stores each call's JSON with its observation step.
    saved = json.loads(episode.save(tmp_path / "episode").read_text())
    results = [s["result"] for s in saved["steps"] if s["type"] == "observation"]
    assert results == [o.data for o in observations]
    assert saved["model"]["settings"]["tools"] == "spatial"


def test_the_text_tool_budget_refuses_and_the_episode_ends_with_an_answer(task, scene_source):
    calls = [native("camera_pose", {"camera": k % 4 + 1}) for k in range(3)]
    script = [reply("", calls), reply("<answer>A</answer>")]
    with ChatServer(script) as server:
        agent = Think3DAgent(make_model(server), tools=SPATIAL, max_tool_calls=2)
        episode = agent.run(task, scene_source)
    observations = [s for s in episode.steps if type(s).__name__ == "ObservationStep"]
    assert [o.error for o in observations][:2] == [None, None]
    assert observations[2].text == (
        "Refused: the budget of 2 geometry tool calls is used up; answer now."
    )
    # After a refused round: one turn without tools.
    assert "tools" not in server.requests[-1] and episode.answer.choice == "A"
    assert episode.settings["max_tool_calls"] == 2


def test_the_paper_set_is_unchanged_and_refuses_spatial_tools(task, scene_source):
    with ChatServer(
        [reply("", [native("camera_pose", {"camera": 2})]), reply("<answer>A</answer>")]
    ) as server:
        episode = Think3DAgent(make_model(server)).run(task, scene_source)
    assert [t["function"]["name"] for t in server.requests[0]["tools"]] == ["render_view"]
    observation = episode.steps[1]
    assert observation.error and "unknown tool 'camera_pose'; the only tool is render_view" in (
        observation.text
    )
    assert episode.settings["tools"] == "think3d"


def test_results_and_reports_record_the_tool_set_and_its_calls(room, room_images, tmp_path):
    from PIL import Image

    from think3d.agent import SceneSource
    from think3d.bench.datasets import Sample
    from think3d.bench.report import tool_use
    from think3d.bench.results import read_results
    from think3d.bench.runner import run_eval

    paths = []
    for number, image in enumerate(room_images, start=1):
        paths.append(str(tmp_path / f"{number}.png"))
        Image.fromarray(image).save(paths[-1])
    sample = Sample("q1", tuple(paths), "Where?", {"A": "left", "B": "right"}, "B", "among",
                    {"benchmark": "mindcube"})  # fmt: skip
    calls = [native("camera_pose", {"camera": 2}), native("locate", {"camera": 1, "x": 500,
                                                                      "y": 2})]  # fmt: skip
    with ChatServer([reply("", calls), reply("<answer>B</answer>")]) as server:
        agent = Think3DAgent(make_model(server), tools=SPATIAL)
        run_eval([sample], agent, tmp_path / "run", concurrency=1,
                 scene_for=lambda sample, images: SceneSource.fixed(room))  # fmt: skip
    (row,) = read_results(tmp_path / "run")
    # The failed locate (background) is an invalid call, not a use.
    assert (row.tools, dict(row.tool_calls), row.invalid_calls) == (
        "spatial", {"camera_pose": 1}, 1,
    )  # fmt: skip
    use = tool_use([row])
    assert use["tools"] == ["spatial"] and use["tool_calls_per_episode"] == {"camera_pose": 1.0}
