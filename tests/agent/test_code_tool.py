"""run_python through the real loop on a loopback server: cells in one kernel per episode,
their tool calls and shown images, the budgets (a cell counts once; only show() costs K), the
trajectory and its page; the kernel ends with the episode."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from think3d.agent import Think3DAgent
from think3d.agent.toolset import ToolSet
from think3d.sandbox import Kernel, KernelError
from think3d.viz.trajectory_page import write_trajectory_page

from ..chat_server import ChatServer, reply
from .conftest import make_model

CODE = ToolSet.parse("code").names


def cell(code: str) -> dict:
    return {"name": "run_python", "arguments": {"code": code}}


@pytest.fixture(params=["bubblewrap", "none"])
def sandbox(request, room):
    if request.param == "bubblewrap":
        try:
            with Kernel(room) as kernel:
                kernel.start()
        except KernelError as exc:
            pytest.skip(f"the sandbox cannot start here: {exc}")
    return request.param


def kernel_folders() -> set[Path]:
    import tempfile

    return set(Path(tempfile.gettempdir()).glob("think3d-kernel-*"))


def test_cells_share_a_kernel_tools_and_budgets(room, task, scene_source, tmp_path, sandbox):
    counted = "n = len(scene.points)\nprint('points:', n)\nscene.cameras[1].image.shape"
    looked = (
        "p = locate(camera=1, box=[400, 400, 600, 700], label='table')\n"
        "v = render_view(camera=2, mode='global', azimuth=30, elevation=20)\n"
        "show(v['image'], 'from camera 2')\n"
        "(p['point'], n)"
    )
    script = [
        reply("", [cell(counted)]),
        reply("", [cell(looked)]),
        reply("", [cell("show(v['image'])\nshow(v['image'])")]),  # one render left of K = 2
        reply("", [cell("1 / 0")]),
        reply("", [cell("print('over the budget')")]),  # the fifth cell: max_tool_calls = 4
        reply("<answer>B</answer>"),
    ]
    before = kernel_folders()
    with ChatServer(script) as server:
        agent = Think3DAgent(
            make_model(server), tools=CODE, max_renders=2, max_tool_calls=4, code_sandbox=sandbox
        )
        episode = agent.run(task, scene_source)
    assert kernel_folders() == before  # the kernel and its scene file are gone
    assert [t["function"]["name"] for t in server.requests[0]["tools"]] == list(CODE)
    steps = [s for s in episode.steps if type(s).__name__ == "ObservationStep"]
    first, second, shown_1, third, shown_2, fourth, fifth = steps
    assert first.text == f"points: {room.num_points}\n{task_image_shape(task)}"
    assert first.data["error"] is None and first.error is None
    assert second.text == f"('P1', {room.num_points})"  # state persisted between cells
    assert shown_1.shown_by == "run_python" and shown_1.render_number == 1
    assert shown_1.text == "Render 1: shown by run_python: from camera 2"
    assert "refused" in third.text.lower() and "render budget of 2" in third.text
    assert shown_2.render_number == 2 and "answer" in shown_2.text.lower()  # the K-th image
    assert fourth.text.startswith("Traceback") and "ZeroDivisionError" in fourth.text
    assert fifth.error == "budget exhausted" and "budget of 4 geometry" in fifth.text
    assert len(episode.renders) == 2 and episode.answer.choice == "B"
    assert episode.settings["code_sandbox"] == sandbox
    # The model read the cell's text in the tool message and the images after it.
    after_second = json.dumps(server.requests[2])
    assert "from camera 2" in after_second
    folder = tmp_path / "episode"
    episode.save(folder)
    saved = json.loads((folder / "trajectory.json").read_text())
    shown = [s for s in saved["steps"] if s.get("shown_by")]
    assert [s["render_number"] for s in shown] == [1, 2]
    page = write_trajectory_page(folder).read_text()
    assert "<pre class='code'>n = len(scene.points)" in page and "run_python image" in page


def task_image_shape(task) -> str:
    from think3d.images import decode_image

    return repr(decode_image(task.images[0].data, "image 1").shape)


def test_an_invalid_cell_is_an_error_observation(room, task, scene_source):
    script = [
        reply("", [{"name": "run_python", "arguments": {"code": 42}}]),
        reply("", [{"name": "run_python", "arguments": {"code": "x" * 9000}}]),
        reply("<answer>A</answer>"),
    ]
    with ChatServer(script) as server:
        agent = Think3DAgent(make_model(server), tools=CODE, code_sandbox="none")
        episode = agent.run(task, scene_source)
    wrong, long = (s for s in episode.steps if type(s).__name__ == "ObservationStep")
    assert wrong.error and "code must be non-empty Python text, got 42" in wrong.text
    assert long.error and "at most 8,000" in long.text
