"""A cell's tool calls are the tool calls: the same JSON to the last digit, named points shared
both ways, state kept between cells and gone after a restart."""

from __future__ import annotations

import json

import numpy as np
import pytest

from think3d.agent.tools import PointBook, ToolError
from think3d.agent.toolset import ToolSet
from think3d.errors import InvalidInputError
from think3d.sandbox import Kernel, KernelError, KernelLimits
from think3d.synthetic import demo_room

SPATIAL = ToolSet.parse("spatial")


@pytest.fixture(scope="module")
def room():
    return demo_room(96, 72)


@pytest.fixture(params=["bubblewrap", "none"])
def kernel(request, room):
    made = Kernel(room, sandbox=request.param, tools=SPATIAL.names)
    try:
        made.start()
    except KernelError as exc:
        pytest.skip(f"the sandbox cannot start here: {exc}")
    with made:
        yield made


def host_tools(room, points: PointBook):
    """What the run_python tool will answer a cell's calls with: the tool set's own
    validation and execution, on the episode's scene and named points."""

    def call(name: str, arguments: dict) -> dict:
        checked = SPATIAL.validate(name, arguments, room.num_cameras)
        if isinstance(checked, ToolError):
            raise InvalidInputError(checked.message)
        output = SPATIAL.execute(room, checked, points, render_number=1, size=64)
        result = dict(output.data or {})
        if output.image is not None:
            result["image"] = output.image
        return result

    return call


def test_a_cells_tools_answer_as_the_tool_calls_do(kernel, room):
    points = PointBook()
    on_call = host_tools(room, points)
    cell = kernel.run(
        "pose = camera_pose(camera=2)\n"
        "p = locate(camera=1, box=[400, 400, 600, 700], label='table')\n"
        "m = measure(a='table', b='camera 2')\n"
        "(pose, p, m)",
        on_call,
    )
    assert cell.error is None, cell.error
    pose, located, measured = eval(cell.value)
    expected = host_tools(room, PointBook())
    assert json.dumps(pose) == json.dumps(expected("camera_pose", {"camera": 2}))
    assert located["point"] == "P1" and points.points[0].point == "P1"
    # Named points are shared both ways: a host call names P2, the cell measures to it.
    on_call("locate", {"camera": 2, "x": 500, "y": 600})
    both = kernel.run("measure(a='P1', b='P2')['distance']", on_call)
    assert float(both.value) == pytest.approx(
        float(
            np.linalg.norm(
                np.subtract(points.points[0].position_world, points.points[1].position_world)
            )
        ),
        abs=1e-6,
    )
    assert measured["to"] == "camera 2" and measured["from"] == "P1"
    drawn = kernel.run("m = top_down_map()\n(m['image'].shape, m['image'].dtype.name)", on_call)
    assert drawn.value == "((64, 64, 3), 'uint8')"


def test_tool_errors_reach_the_code_and_state_persists(kernel, room):
    on_call = host_tools(room, PointBook())
    refused = kernel.run(
        "try:\n    locate(camera=9, x=1, y=1)\n    said = 'no error'\n"
        "except ToolError as error:\n    said = str(error)\nsaid",
        on_call,
    )
    assert refused.value == repr("Error: camera 9 does not exist; cameras are numbered 1 to 4 "
                                 "(one per input image).")  # fmt: skip
    kernel.run("kept = np.arange(3)", on_call)
    assert kernel.run("kept.sum()", on_call).value == "np.int64(3)"
    assert kernel.run("scene.cameras[2].width, len(scene.points)").value == (
        f"({room.camera(2).width}, {room.num_points})"
    )


def test_shown_images_come_back_and_can_be_refused(room):
    kernel = Kernel(room, sandbox="none", limits=KernelLimits(cell_seconds=10))
    shown = []

    def on_show(image, caption):
        shown.append(caption)
        return None if len(shown) == 1 else "Refused: the render budget of 1 is used up."

    with kernel:
        cell = kernel.run(
            "show(np.zeros((8, 12, 3), np.uint8), 'first')\n"
            "try:\n    show(np.zeros((8, 12, 3), np.uint8), 'second')\n"
            "except ToolError as error:\n    print(error)\n",
            on_show=on_show,
        )
        assert [caption for _, caption in cell.images] == ["first"]
        assert cell.images[0][0].shape == (8, 12, 3)
        assert "budget of 1 is used up" in cell.output
        wrong = kernel.run("show(np.zeros((8, 12), np.float32))", on_show=on_show)
        assert "H x W x 3 uint8" in wrong.error


def test_an_image_too_large_to_show_is_the_codes_error_not_the_kernels_end(room):
    with Kernel(room, sandbox="none") as kernel:
        big = kernel.run("show(np.zeros((4096, 4096, 3), np.uint8))", on_show=lambda i, c: None)
        assert "1 to 2048 pixels a side" in big.error and not big.restarted
        assert kernel.run("'alive'").value == "'alive'"
