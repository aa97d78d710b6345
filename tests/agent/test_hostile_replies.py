"""Whatever a server sends, an episode ends as answered, unparsed, no_answer or model_error.

Each malformed HTTP 200 body below crashed the loop before the reply parser
(``think3d.models.openai_chat.parse_completion``) became the one place replies are read.
"""

from __future__ import annotations

import contextlib
import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from think3d.agent import Think3DAgent
from think3d.errors import ModelError
from think3d.models.openai_chat import parse_completion

from ..chat_server import ChatServer, raw, reply
from ..strategies import JSON_VALUES, fuzz
from .conftest import make_model

ENDINGS = {"answered", "unparsed", "no_answer", "turn_limit", "model_error"}


def completion(message: object = None, *, usage: object = None, **choice: object) -> str:
    body: dict = {"choices": [{"index": 0, "message": message, **choice}]}
    if usage is not None:
        body["usage"] = usage
    return json.dumps(body)


MALFORMED = {
    "empty body": "",
    "truncated JSON": '{"choices": [{"message": {"content": "<answ',
    "not an object": "[1, 2, 3]",
    "no choices": '{"choices": []}',
    "choices not a list": '{"choices": {"0": {}}}',
    "choice without message": '{"choices": [{"index": 0}]}',
    "message null": completion(None),
    "content a list of parts": completion({"content": [{"type": "text", "text": "A"}]}),
    "content a number": completion({"content": 7}),
    "tool call without function": completion({"content": "", "tool_calls": [{"id": "c1"}]}),
    "tool_calls not a list": completion({"content": "", "tool_calls": "render_view"}),
    "tool call not an object": completion({"content": "", "tool_calls": [3]}),
    "token counts as strings": completion(
        {"content": "<answer>A</answer>"}, usage={"prompt_tokens": "100", "completion_tokens": 5}
    ),
    "usage a list": completion({"content": "<answer>A</answer>"}, usage=[1, 2]),
    "a 5000-digit number": '{"choices": [{"message": {"content": "x"}}], "n": ' + "9" * 5000 + "}",
    "deep nesting": "[" * 100_000 + "]" * 100_000,
    "not UTF-8": b'{"choices": [{"message": {"content": "\xff\xfe"}}]}',
}


@pytest.mark.parametrize("name", MALFORMED)
def test_a_malformed_200_reply_is_a_model_error_of_the_episode(name, task, scene_source):
    with ChatServer([raw(MALFORMED[name])]) as server:
        episode = Think3DAgent(make_model(server)).run(task, scene_source)
    assert episode.status == "model_error"
    assert episode.error.startswith("scripted-vlm: ") and len(episode.error) < 200


def test_a_body_cut_off_in_transit_is_retried_then_a_model_error(task, scene_source):
    body = completion({"content": "<answer>A</answer>"})
    script = [raw(body, content_length=len(body) + 50)] * 3
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server, attempts=3, timeout=2.0)).run(task, scene_source)
    assert episode.status == "model_error" and "after 3 attempts" in episode.error


@pytest.mark.parametrize("header", ["soon", "nan", "inf", "-5", "Mon, 99 Foo 2026 99:99:99 GMT"])
def test_an_unreadable_retry_after_falls_back_to_our_backoff(header, task, scene_source):
    waits: list[float] = []
    script = [raw('{"error": {}}', status=429, retry_after=header), reply("<answer>B</answer>")]
    with ChatServer(script) as server:
        model = make_model(server, sleep=waits.append)
        episode = Think3DAgent(model).run(task, scene_source)
    assert episode.status == "answered" and episode.answer.choice == "B"
    assert len(waits) == 1 and math.isfinite(waits[0]) and 0 <= waits[0] <= 5.0


def test_tool_calls_past_the_limit_are_dropped():
    calls = [
        {"id": f"c{k}", "type": "function", "function": {"name": "render_view", "arguments": "{}"}}
        for k in range(100)
    ]
    parsed = parse_completion(completion({"content": "", "tool_calls": calls}))
    assert [c.id for c in parsed.tool_calls] == [f"c{k}" for k in range(16)]


def test_an_object_as_arguments_and_a_missing_id_are_read():
    calls = [{"function": {"name": "render_view", "arguments": {"camera": 1}}}]
    parsed = parse_completion(completion({"content": None, "tool_calls": calls}))
    (call,) = parsed.tool_calls
    assert call.name == "render_view" and json.loads(call.arguments) == {"camera": 1}
    assert call.id.startswith("call_") and parsed.text == ""


# Bodies near the real schema, so that the fuzzing reaches past the first checks.
near_schema = st.fixed_dictionaries(
    {
        "choices": st.lists(
            st.fixed_dictionaries(
                {},
                optional={
                    "message": st.fixed_dictionaries(
                        {},
                        optional={
                            "content": JSON_VALUES,
                            "tool_calls": st.lists(
                                st.fixed_dictionaries(
                                    {},
                                    optional={
                                        "id": JSON_VALUES,
                                        "function": st.fixed_dictionaries(
                                            {},
                                            optional={
                                                "name": JSON_VALUES,
                                                "arguments": JSON_VALUES,
                                            },
                                        )
                                        | JSON_VALUES,
                                    },
                                )
                                | JSON_VALUES,
                                max_size=3,
                            )
                            | JSON_VALUES,
                        },
                    )
                    | JSON_VALUES,
                    "finish_reason": JSON_VALUES,
                },
            )
            | JSON_VALUES,
            max_size=2,
        )
        | JSON_VALUES,
    },
    optional={
        "usage": st.dictionaries(
            st.sampled_from(["prompt_tokens", "completion_tokens"]), JSON_VALUES
        )
        | JSON_VALUES
    },
)


@fuzz(5)
@given(body=near_schema | JSON_VALUES)
def test_property_any_json_body_is_a_reply_or_a_model_error(body):
    try:
        parsed = parse_completion(json.dumps(body))
    except ModelError as exc:
        assert str(exc) and "\n" not in str(exc)
    else:
        assert isinstance(parsed.text, str) and parsed.usage.total_tokens >= 0


@fuzz(5)
@given(body=st.binary(max_size=200))
def test_property_any_bytes_are_a_reply_or_a_model_error(body):
    with contextlib.suppress(ModelError):
        parse_completion(body)


@fuzz()
@given(body=near_schema)
def test_property_any_reply_through_the_loop_ends_the_episode(
    body, echo_server, task, scene_source
):
    # The same body for every turn: whatever it asks for, the loop must end.
    server, current = echo_server
    current["body"] = json.dumps(body)
    episode = Think3DAgent(make_model(server, attempts=1)).run(task, scene_source)
    assert episode.status in ENDINGS


@pytest.fixture(scope="module")
def echo_server():
    """One server for every example (starting one costs half a second): it sends
    ``current["body"]`` to each request."""
    current = {"body": ""}
    with ChatServer(responder=lambda _request: raw(current["body"])) as server:
        yield server, current
