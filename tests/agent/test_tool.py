"""The render_view tool: a valid JSON Schema that states the senses; validation and coercion."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from think3d.agent.tools import RENDER_VIEW, RenderArgs, ToolError, caption, validate_arguments
from think3d.errors import InvalidInputError

from ..strategies import JSON_VALUES, fuzz


def test_schema_is_valid_json_schema_and_matches_the_validator():
    schema = RENDER_VIEW.parameters(4)
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    good = {"camera": 2, "mode": "global", "azimuth": 45, "elevation": 30}
    assert validator.is_valid(good)
    assert isinstance(validate_arguments(good, 4), RenderArgs)
    for bad in (
        {**good, "camera": 5},
        {**good, "mode": "orbit"},
        {**good, "azimuth": 181},
        {**good, "elevation": -91},
        {k: v for k, v in good.items() if k != "mode"},
    ):
        assert not validator.is_valid(bad)
        assert isinstance(validate_arguments(bad, 4), ToolError)


def test_description_states_the_angle_senses_in_words():
    text = RENDER_VIEW.description + json.dumps(RENDER_VIEW.parameters(3))
    for phrase in (
        "azimuth > 0 shows the scene from further to the anchor camera's right",
        "elevation 90 looks straight down only when the anchor camera looks horizontally",
        "azimuth > 0 turns right",
        "elevation > 0 looks up",
        "1 to 3",
    ):
        assert phrase in text


@pytest.mark.parametrize(
    ("raw", "expected"),
    [
        (
            '{"camera": "2", "mode": " Global ", "azimuth": "45", "elevation": "30.5"}',
            RenderArgs(2, "global", 45.0, 30.5),
        ),
        (
            {"camera": 3.0, "mode": "ego", "azimuth": -180, "elevation": 90},
            RenderArgs(3, "ego", -180.0, 90.0),
        ),
        (
            {"camera": 1, "mode": "EGO", "azimuth": "10°", "elevation": 0},
            RenderArgs(1, "ego", 10.0, 0.0),
        ),
    ],
)
def test_coercion(raw, expected):
    assert validate_arguments(raw, 3) == expected


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        ("{not json", "not valid JSON"),
        ("[1, 2]", "must be a JSON object"),
        ({"camera": 1, "mode": "ego", "azimuth": 0}, "missing argument(s) elevation"),
        (
            {"camera": 1, "mode": "ego", "azimuth": 0, "elevation": 0, "zoom": 2},
            "unknown argument(s) zoom",
        ),
        ({"camera": 0, "mode": "ego", "azimuth": 0, "elevation": 0}, "numbered 1 to 3"),
        ({"camera": 1.5, "mode": "ego", "azimuth": 0, "elevation": 0}, "integer"),
        ({"camera": True, "mode": "ego", "azimuth": 0, "elevation": 0}, "integer"),
        ({"camera": 1, "mode": "top", "azimuth": 0, "elevation": 0}, "'global' or 'ego'"),
        ({"camera": 1, "mode": "ego", "azimuth": "left", "elevation": 0}, "number of degrees"),
        ({"camera": 1, "mode": "ego", "azimuth": 0, "elevation": 120}, "-90 to 90"),
        ({"camera": 1, "mode": "ego", "azimuth": float("nan"), "elevation": 0}, "number"),
    ],
)
def test_invalid_arguments_say_what_is_wrong_and_what_is_allowed(raw, message):
    result = validate_arguments(raw, 3)
    assert isinstance(result, ToolError)
    assert message in result.message
    assert result.message.startswith("Error:")


def test_caption():
    assert caption(2, RenderArgs(3, "global", 45.0, 30.0)) == (
        "Render 2: camera 3, global, azimuth 45°, elevation 30°"
    )


def test_table3_rows_are_cumulative_presets_of_the_one_tool():
    row1, row2, row3, row4 = (RENDER_VIEW.ablated(f"table3-row{k}") for k in range(1, 5))
    # Row 1, 3D reconstruction only: no camera argument, global views, a scene-fixed anchor.
    assert row1.anchor == "scene" and "camera" not in row1.parameters(4)["properties"]
    assert row1.parameters(4)["properties"]["mode"]["enum"] == ["global"]
    # Row 2, + camera anchor: camera 1, still no choice and no ego.
    assert row2.anchor == "camera" and not row2.camera_choice and row2.modes == ("global",)
    assert validate_arguments(
        {"mode": "global", "azimuth": 10, "elevation": 0}, 4, spec=row2
    ) == RenderArgs(1, "global", 10.0, 0.0)
    assert isinstance(
        validate_arguments(
            {"camera": 2, "mode": "global", "azimuth": 0, "elevation": 0}, 4, spec=row2
        ),
        ToolError,
    )
    # Row 3, + camera choice: the camera argument is back, ego is not.
    assert row3.parameters(4)["properties"]["camera"]["maximum"] == 4
    refused = validate_arguments(
        {"camera": 1, "mode": "ego", "azimuth": 0, "elevation": 0}, 4, spec=row3
    )
    assert isinstance(refused, ToolError) and "'global'" in refused.message
    assert "ego" not in row3.description and "ego" not in json.dumps(row3.parameters(4))
    # Row 4, + ego views: the full tool.
    assert row4 == RENDER_VIEW and RENDER_VIEW.ablation == "table3-row4"
    assert [r.ablation for r in (row1, row2, row3)] == ["table3-row1", "table3-row2", "table3-row3"]
    assert RENDER_VIEW.ablated(None) is RENDER_VIEW
    with pytest.raises(InvalidInputError, match="table3-row1"):
        RENDER_VIEW.ablated("no-anchor")


def test_every_sentence_the_model_reads_fits_its_views():
    ours, paper = RENDER_VIEW, RENDER_VIEW.with_view_preset("paper")
    assert "reproduces the anchor camera's own view" not in ours.description
    assert "backs away" in ours.description and "110°" in ours.description
    assert "reproduces the anchor camera's own view" in paper.description
    assert "backs away" not in paper.description and "wider field" not in paper.description
    assert ours.view_options.back_off and not paper.view_options.back_off
    assert paper.view_options.ego_fov_deg is None and paper.view_options.center == "mean"
    row2 = RENDER_VIEW.ablated("table3-row2")
    assert "anchored at camera 1" in row2.description and "Pick an anchor" not in row2.description


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(
        np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    )


def test_global_view_sentences_are_true_for_an_anchor_that_looks_away_from_the_center(room):
    """The old sentences said "orbits ..., looking at it", "from further back" and "elevation
    90 is top-down": false for an anchor turned away from the centre, for a view that needs no
    back-off, and for a pitched anchor. The sentences now say what the views do; this checks it."""
    from dataclasses import replace as replaced

    from think3d.geometry import ViewOptions, look_at, make_view
    from think3d.scene import Camera

    text = " ".join(RENDER_VIEW.sentences())
    assert "looking at it" not in text and "keeps the angle it had to the center" in text
    assert "from further back only when it had to back away" in text
    center = room.center
    anchor = room.cameras[0]
    # Turn the anchor 60° away from the centre about the world's vertical (y down).
    to_center = center - anchor.t
    turn = np.radians(60.0)
    rotate = np.array(
        [[np.cos(turn), 0, np.sin(turn)], [0, 1, 0], [-np.sin(turn), 0, np.cos(turn)]]
    )
    away = look_at(anchor.t, anchor.t + rotate @ to_center)
    turned = Camera(K=anchor.K, R=away, t=anchor.t, width=anchor.width, height=anchor.height)
    start = _angle(turned.R[:, 2], center - turned.t)
    no_back_off = ViewOptions(back_off=False)
    for azimuth in (-90.0, 0.0, 45.0, 135.0):
        view = make_view(room, turned, "global", azimuth, 0.0, 96, view_options=no_back_off)
        axis, eye = view.camera.R[:, 2], view.camera.t
        assert _angle(axis, center - eye) == pytest.approx(start, abs=1e-6)  # still looks past
    # No back-off needed (the anchor's own view shows most of the scene from far enough):
    # azimuth 0 and elevation 0 is the anchor's own viewpoint, not one "further back".
    far = replaced(anchor, t=center + 6.0 * (anchor.t - center))
    view = make_view(room, far, "global", 0.0, 0.0, 96)
    assert np.allclose(view.camera.t, far.t) and np.allclose(view.camera.R, far.R)
    # Elevation is measured from the anchor's pitch: a camera pitched 30° down reaches the
    # vertical at elevation 60, and at 90 it has gone 30° past it.
    pitched = look_at(far.t, center)
    camera = replaced(far, R=pitched)
    down = np.array([0.0, 1.0, 0.0])
    pitch = 90.0 - _angle(pitched[:, 2], down)
    top = make_view(room, camera, "global", 0.0, 90.0, 96, view_options=no_back_off).camera
    assert _angle(top.R[:, 2], down) == pytest.approx(pitch, abs=1e-6)
    assert pitch > 1.0  # the test scene's anchor does look down, so 90 is not straight down


HUGE = [
    '{"camera": ' + "1" * 400 + ', "mode": "global", "azimuth": 0, "elevation": 0}',
    '{"camera": ' + "1" * 5000 + ', "mode": "global", "azimuth": 0, "elevation": 0}',
    '{"camera": 1, "mode": "global", "azimuth": 1e999, "elevation": 0}',
    "[" * 5000 + "]" * 5000,
    "[" * 100_000,
    '{"camera": 1, "mode": "' + "x" * 1_000_000 + '", "azimuth": 0, "elevation": 0}',
    {"camera": 10**400, "mode": "global", "azimuth": 0, "elevation": 0},
    {"camera": 1, "mode": "global", "azimuth": -(10**400), "elevation": 0},
]


@pytest.mark.parametrize("raw", HUGE, ids=range(len(HUGE)))
@pytest.mark.parametrize("name", ["render_view", ""])
def test_huge_numbers_and_deep_nesting_are_tool_errors_with_a_bounded_echo(raw, name):
    checked = validate_arguments(raw, 4, name)
    assert isinstance(checked, ToolError) and len(checked.message) < 400


near_arguments = st.fixed_dictionaries(
    {},
    optional={
        "camera": JSON_VALUES | st.integers(-(10**500), 10**500),
        "mode": JSON_VALUES | st.sampled_from(["global", "ego", " EGO ", "orbit"]),
        "azimuth": JSON_VALUES | st.floats(-400, 400),
        "elevation": JSON_VALUES | st.floats(-100, 100),
    },
)


@fuzz(5)
@given(arguments=near_arguments | JSON_VALUES, as_text=st.booleans(), name=st.text(max_size=12))
def test_property_any_arguments_are_render_args_or_a_bounded_tool_error(arguments, as_text, name):
    raw = json.dumps(arguments) if as_text else arguments
    for tool_name in ("render_view", "", name):
        checked = validate_arguments(raw, 4, tool_name)
        if isinstance(checked, RenderArgs):
            assert 1 <= checked.camera <= 4 and checked.mode in ("global", "ego")
            assert -180 <= checked.azimuth <= 180 and -90 <= checked.elevation <= 90
        else:
            assert isinstance(checked, ToolError) and len(checked.message) < 400


@pytest.mark.parametrize("ablation", [None, "table3-row1"])
@pytest.mark.parametrize("arguments", [(2, "global", 45.0, 30.0), (1, "ego", -60.0, 10.0)])
def test_the_view_camera_is_the_one_the_render_uses(room, ablation, arguments):
    from think3d.agent.tools import render_tool_view, tool_view_camera

    spec = RENDER_VIEW.ablated(ablation)
    args = RenderArgs(*arguments)
    result, _ = render_tool_view(spec, room, args, 1, 96)
    camera = tool_view_camera(spec, room, args, 96)
    assert np.allclose(camera.c2w, result.camera.c2w) and np.allclose(camera.K, result.camera.K)
