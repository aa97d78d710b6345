"""The Python API at its input boundary: any argument is a render or an InvalidInputError."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from think3d.errors import InvalidInputError
from think3d.render import render_view
from think3d.synthetic import demo_room

from .strategies import fuzz


@pytest.fixture(scope="module")
def room():
    return demo_room(32, 24)


@pytest.mark.parametrize(
    "bad",
    [
        {"camera": 10**400},
        {"azimuth": 10**400},
        {"elevation": -(10**5000)},
        {"size": "512"},  # once read as (5, 1)
        {"size": 10**400},
        {"size": 100_000},
        {"size": (10**400, 2)},
        {"size": (64.0, 48)},
    ],
)
def test_hostile_arguments_are_input_errors_with_bounded_messages(room, bad):
    arguments = {"camera": 1, "mode": "global", "azimuth": 0.0, "elevation": 0.0, "size": 64}
    arguments |= bad
    with pytest.raises(InvalidInputError) as caught:
        render_view(room, **arguments)
    assert len(str(caught.value)) < 200


anything = (
    st.none()
    | st.booleans()
    | st.integers(-(10**500), 10**500)
    | st.floats()
    | st.text(max_size=8)
    | st.tuples(st.integers(-5, 5000), st.integers(-5, 5000))
)


@fuzz(2)
@given(
    camera=anything | st.integers(0, 5),
    mode=anything | st.sampled_from(["global", "ego"]),
    azimuth=anything | st.floats(-200, 200),
    elevation=anything | st.floats(-100, 100),
    size=anything | st.integers(1, 80),
)
def test_property_render_view_renders_or_refuses(room, camera, mode, azimuth, elevation, size):
    try:
        result = render_view(room, camera, mode, azimuth, elevation, size)
    except InvalidInputError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 300
    else:
        assert result.image.ndim == 3 and max(result.image.shape[:2]) <= 4096


@pytest.mark.parametrize(
    "settings_",
    [
        {"max_renders": "3"},
        {"max_renders": -1},
        {"max_turns": 0},
        {"render_size": 100_000},
        {"render_size": True},
    ],
)
def test_agent_settings_of_the_wrong_type_or_range_are_input_errors(settings_):
    from think3d.agent import Think3DAgent

    with pytest.raises(InvalidInputError, match="must be an integer"):
        Think3DAgent(model=None, **settings_)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "fields",
    [{"question": None}, {"images": ["a.png"]}, {"options": {"A": 1}}, {"id": 7}],
)
def test_a_task_of_the_wrong_shape_is_an_input_error(fields):
    from think3d.agent import Task

    with pytest.raises(InvalidInputError, match="task:"):
        Task(**({"question": "q", "images": ()} | fields))
