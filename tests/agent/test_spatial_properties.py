"""Property tests of the spatial tools' arguments: whatever a model sends (wrong types, huge
numbers, out-of-range coordinates, unknown points), validation gives typed arguments or a
bounded error, and execution gives a result with finite JSON or an input error; nothing else
escapes."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from think3d.agent.tools import ToolError
from think3d.agent.toolset import (
    CameraPoseArgs,
    LocateArgs,
    MapArgs,
    MeasureArgs,
    PointBook,
    ToolSet,
)
from think3d.errors import InvalidInputError

from ..strategies import JSON_VALUES, fuzz

SPATIAL = ToolSet.parse("spatial")
NUMBERS = (
    st.integers(-(10**500), 10**500)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.floats(-50, 1050)
    | st.integers(0, 1000).map(str)
)
PLACES = st.sampled_from(["P1", "p1", "P2", "P99", "table", "camera 2", "Camera 4", "camera 9",
                          " cam 1 ", "", "sofa"]) | st.text(max_size=90)  # fmt: skip
ARGUMENTS = {
    "camera_pose": st.fixed_dictionaries(
        {}, optional={"camera": JSON_VALUES | NUMBERS, "relative_to": JSON_VALUES | NUMBERS}
    ),
    "locate": st.fixed_dictionaries(
        {},
        optional={
            "camera": st.integers(-2, 6) | JSON_VALUES,
            "x": NUMBERS | JSON_VALUES,
            "y": NUMBERS | JSON_VALUES,
            "box": st.lists(NUMBERS, min_size=0, max_size=6) | JSON_VALUES,
            "label": st.text(max_size=100) | JSON_VALUES,
            "extra": JSON_VALUES,
        },
    ),
    "measure": st.fixed_dictionaries(
        {}, optional={"a": PLACES | JSON_VALUES, "b": PLACES, "facing": PLACES | JSON_VALUES}
    ),
    "top_down_map": st.fixed_dictionaries({}, optional={"size": JSON_VALUES}),
}
TYPES = {
    "camera_pose": CameraPoseArgs,
    "locate": LocateArgs,
    "measure": MeasureArgs,
    "top_down_map": MapArgs,
}


def finite_json(value) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(finite_json(v) for v in value.values())
    if isinstance(value, list):
        return all(finite_json(v) for v in value)
    return value is None or isinstance(value, str | int)


@pytest.fixture(scope="module")
def book(room) -> PointBook:
    points = PointBook()
    for arguments in ({"camera": 1, "box": [400, 400, 600, 700], "label": "table"},):
        checked = SPATIAL.validate("locate", arguments, 4)
        SPATIAL.execute(room, checked, points, render_number=1)
    return points


@pytest.mark.parametrize("name", list(ARGUMENTS))
def test_property_any_arguments_are_typed_or_a_bounded_error(room, book, name):
    @fuzz(3)
    @given(arguments=ARGUMENTS[name] | JSON_VALUES, as_text=st.booleans())
    def check(arguments, as_text):
        raw = json.dumps(arguments) if as_text else arguments
        checked = SPATIAL.validate(name, raw, room.num_cameras)
        if isinstance(checked, ToolError):
            assert checked.message.startswith("Error:") and len(checked.message) < 600
            return
        assert isinstance(checked, TYPES[name])
        points = PointBook(list(book.points))
        try:
            output = SPATIAL.execute(room, checked, points, render_number=1, size=96)
        except InvalidInputError as exc:
            assert len(str(exc)) < 600
            return
        assert output.tool == name and output.text
        assert finite_json(output.data) and json.loads(json.dumps(output.data)) == output.data

    check()


def test_valid_calls_name_points_in_order_and_by_label(room):
    points = PointBook()
    for number, box in enumerate(([400, 400, 600, 700], [100, 500, 300, 900]), start=1):
        checked = SPATIAL.validate("locate", {"camera": 1, "box": box, "label": f"L{number}"}, 4)
        assert SPATIAL.execute(room, checked, points, render_number=1).data["point"] == (
            f"P{number}"
        )
    checked = SPATIAL.validate("measure", {"a": "l1", "b": "P2"}, 4)
    measured = SPATIAL.execute(room, checked, points, render_number=1).data
    assert (measured["from"], measured["to"]) == ("P1", "P2")
    with pytest.raises(InvalidInputError, match="face something else"):
        SPATIAL.execute(
            room, SPATIAL.validate("measure", {"a": "P1", "b": "P2", "facing": "L1"}, 4),
            points, render_number=1,
        )  # fmt: skip
    assert SPATIAL.validate("locate", {"camera": 1, "x": 10}, 4).message.startswith(
        "Error: missing argument y"
    )
    both = SPATIAL.validate("locate", {"camera": 1, "x": 1, "y": 1, "box": [0, 0, 9, 9]}, 4)
    assert "either x and y, or box" in both.message
    assert "outside the image" in SPATIAL.validate("locate", {"camera": 1, "x": 1001, "y": 0},
                                                   4).message  # fmt: skip
    assert (
        "unknown tool 'zoom'; the tools are render_view, camera_pose"
        in SPATIAL.validate("zoom", {}, 4).message
    )
