"""The agent loop against a real Chat Completions server on loopback (real openai client)."""

from __future__ import annotations

import json
import logging
import time

import pytest

from think3d.agent import Policy, SceneSource, Think3DAgent

from ..chat_server import ChatServer, error, reply, stall
from .conftest import SECRET, make_model


def dump(value) -> str:
    return json.dumps(value, ensure_ascii=False)


def call(camera, mode, azimuth, elevation):
    return {
        "arguments": {"camera": camera, "mode": mode, "azimuth": azimuth, "elevation": elevation}
    }


def images_in(message) -> int:
    content = message.get("content")
    if not isinstance(content, list):
        return 0
    return sum(part["type"] == "image_url" for part in content)


def texts_in(message) -> list[str]:
    content = message.get("content")
    if isinstance(content, str):
        return [content]
    return [part["text"] for part in content or [] if part["type"] == "text"]


def test_full_episode_two_renders_then_an_answer(task, scene_source, tmp_path):
    script = [
        reply("Let me look from the right.", [call(2, "global", 45, 30)]),
        reply("And turn right from camera 1.", [call(1, "ego", 90, 0)]),
        reply("The red cube is on the right. <answer>B</answer>"),
    ]
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server)).run(task, scene_source)
    assert episode.status == "answered" and episode.answer.choice == "B" and episode.answer.strict
    assert len(episode.renders) == 2
    first, second, third = server.requests
    # Request 1: system prompt, the question with options, four labeled images, the tool.
    assert [m["role"] for m in first["messages"]] == ["system", "user"]
    assert "render_view" in first["messages"][0]["content"]
    user = first["messages"][1]
    assert images_in(user) == 4
    labels = [t for t in texts_in(user) if t.startswith("Image")]
    assert labels == [f"Image {k} (camera {k}):" for k in range(1, 5)]
    assert "B. right" in texts_in(user)[0]
    assert first["tools"][0]["function"]["name"] == "render_view"
    assert first["tools"][0]["function"]["parameters"]["properties"]["camera"]["maximum"] == 4
    # The paper's 1,024 tokens per turn: the one default (limits.MAX_TURN_TOKENS) of eval,
    # serve, ask and RL (RLConfig.max_turn_tokens).
    from think3d.limits import MAX_TURN_TOKENS
    from think3d.rl.config import RLConfig

    assert first["max_tokens"] == MAX_TURN_TOKENS == RLConfig().max_turn_tokens == 1024
    # Request 2: the assistant's call, a tool message (its caption: APIs take text only there)
    # and a user message with the image alone (the caption is not repeated).
    roles = [m["role"] for m in second["messages"]]
    assert roles == ["system", "user", "assistant", "tool", "user"]
    assistant, tool, render = second["messages"][2:]
    assert assistant["tool_calls"][0]["function"]["name"] == "render_view"
    assert tool["tool_call_id"] == assistant["tool_calls"][0]["id"]
    assert tool["content"] == "Render 1: camera 2, global, azimuth 45°, elevation 30°"
    assert images_in(render) == 1 and texts_in(render) == []
    # Request 3: every original and both renders are still in the context.
    assert sum(images_in(m) for m in third["messages"]) == 6
    assert "Render 2: camera 1, ego, azimuth 90°, elevation 0°" in dump(third)
    assert "tools" in third
    path = episode.save(tmp_path / "episode")
    saved = json.loads(path.read_text())
    assert saved["answer"] == {"choice": "B", "method": "tag", "strict": True}
    assert saved["renders"] == 2 and (tmp_path / "episode" / saved["steps"][1]["image"]).is_file()
    assert saved["usage"] == {"prompt_tokens": 300, "completion_tokens": 60}
    assert saved["seconds"]["render"] > 0 and saved["seconds"]["model"] > 0


def test_after_k_renders_the_caption_says_answer_and_a_further_call_is_refused(task, scene_source):
    # The rule RL follows (rl.environment): the K-th render's caption ends with the final-turn
    # instruction, the tool stays offered; a call beyond K is refused, and after that refused
    # round (RL's K + 1-th tool iteration) the model is asked once more without tools.
    script = [
        reply("", [call(1, "global", 0, 90)]),
        reply("", [call(2, "ego", -30, 0)]),
        reply("", [call(3, "ego", 30, 0)]),
        reply("<answer>A</answer>"),
    ]
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server), max_renders=2).run(task, scene_source)
    assert episode.answer.choice == "A" and len(server.requests) == 4
    third, last = server.requests[2], server.requests[3]
    assert "tools" in third  # the tool stays offered after the K-th render
    tools = [m for m in third["messages"] if m["role"] == "tool"]
    assert tools[-1]["content"].endswith("You have used all 2 renders. Answer now: give the "
                                         "letter of your final answer inside answer tags, for "
                                         "example <answer>B</answer>.")  # fmt: skip
    assert "You have used all" not in tools[0]["content"]
    assert not any(m["role"] == "user" and "You have used all" in dump(m) for m in
                   third["messages"])  # fmt: skip
    assert "tools" not in last and [o.error for o in episode.steps[-3:-2]] == ["budget exhausted"]


def test_a_model_that_answers_after_the_kth_render_needs_no_extra_turn(task, scene_source):
    script = [reply("", [call(1, "global", 0, 90)]), reply("<answer>C</answer>")]
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server), max_renders=1).run(task, scene_source)
    assert episode.answer.choice == "C" and len(server.requests) == 2
    assert "tools" in server.requests[1]


def test_calls_beyond_the_budget_are_refused_in_order(task, scene_source):
    script = [
        reply(
            "", [call(1, "global", 10, 10), call(2, "global", 20, 20), call(3, "global", 30, 30)]
        ),
        reply("<answer>D</answer>"),
    ]
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server), max_renders=2).run(task, scene_source)
    observations = [s for s in episode.steps if type(s).__name__ == "ObservationStep"]
    assert [o.render_number for o in observations] == [1, 2, None]
    assert observations[2].error == "budget exhausted"
    tools = [m for m in server.requests[1]["messages"] if m["role"] == "tool"]
    assert len(tools) == 3 and tools[2]["content"].startswith("Refused")
    assert "You have used all 2 renders" in tools[1]["content"]
    # After the refused round the model is asked without tools (RL ends its rollout there).
    assert "tools" not in server.requests[1]


def test_invalid_camera_is_an_error_observation_and_the_loop_goes_on(task, scene_source):
    script = [
        reply("", [call(9, "global", 0, 0)]),
        reply("", [call(2, "ego", 0, 0)]),
        reply("<answer>B</answer>"),
    ]
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server)).run(task, scene_source)
    assert episode.answer.choice == "B" and len(episode.renders) == 1
    tool = next(m for m in server.requests[1]["messages"] if m["role"] == "tool")
    assert "camera 9 does not exist" in tool["content"] and "1 to 4" in tool["content"]
    # The invalid call did not use the budget: the next valid one is render 1.
    assert episode.renders[0].render_number == 1


def test_text_protocol_with_malformed_json(task, scene_source):
    script = [
        reply('<tool_call>{"name": "render_view", "arguments": {"camera": 1,}}</tool_call>'),
        reply(
            '<tool_call>{"name": "render_view", "arguments": {"camera": "2", '
            '"mode": "Global", "azimuth": "45", "elevation": 30}}</tool_call>'
        ),
        reply("<answer>C</answer>"),
    ]
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server), protocol="text").run(task, scene_source)
    assert episode.answer.choice == "C" and len(episode.renders) == 1
    assert episode.renders[0].args.camera == 2 and episode.renders[0].args.mode == "global"
    assert all("tools" not in request for request in server.requests)
    system = server.requests[0]["messages"][0]["content"]
    assert "<tools>" in system and "<tool_call>" in system
    error_message = server.requests[1]["messages"][-1]
    assert error_message["role"] == "user"
    assert "<tool_response>" in texts_in(error_message)[0]
    assert "not valid JSON" in texts_in(error_message)[0]
    assert [m["role"] for m in server.requests[1]["messages"]] == [
        "system",
        "user",
        "assistant",
        "user",
    ]


def test_a_reply_without_an_answer_is_recorded_as_unparsed(task, scene_source):
    with ChatServer([reply("I am not sure what to say.")]) as server:
        episode = Think3DAgent(make_model(server)).run(task, scene_source)
    assert episode.status == "unparsed"
    assert episode.answer.choice is None and episode.answer.method == "none"


def test_endless_invalid_calls_hit_the_turn_cap(task, scene_source):
    script = [reply("", [call(0, "ego", 0, 0)]) for _ in range(4)] + [reply("no idea")]
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server), max_renders=3, max_turns=4).run(
            task, scene_source
        )
    assert len(server.requests) == 5 and "tools" not in server.requests[-1]
    assert episode.status == "turn_limit"


def test_http_429_is_retried_after_retry_after(task, scene_source):
    waits: list[float] = []

    def sleep(seconds):
        waits.append(seconds)
        time.sleep(seconds)

    with ChatServer([error(429, retry_after="1"), reply("<answer>B</answer>")]) as server:
        episode = Think3DAgent(make_model(server, sleep=sleep)).run(task, scene_source)
    assert episode.answer.choice == "B"
    assert waits == [1.0]
    assert server.times[1] - server.times[0] >= 1.0
    assert episode.steps[0].reply.attempts == 2


def test_5xx_retries_with_backoff(task, scene_source):
    waits: list[float] = []
    with ChatServer([error(503), error(502), reply("<answer>A</answer>")]) as server:
        episode = Think3DAgent(make_model(server, sleep=waits.append)).run(task, scene_source)
    assert episode.answer.choice == "A" and len(waits) == 2 and waits[1] > waits[0]


def test_timeouts_are_retried_then_recorded_as_a_failure(task, scene_source, tmp_path, caplog):
    caplog.set_level(logging.DEBUG)
    with ChatServer([stall(1.5), stall(1.5)]) as server:
        model = make_model(server, timeout=0.3, attempts=2)
        episode = Think3DAgent(model).run(task, scene_source)
    assert episode.status == "model_error" and "APITimeoutError" in episode.error
    assert len(server.requests) == 2
    saved = episode.save(tmp_path / "failed").read_text()  # nothing lost
    assert json.loads(saved)["status"] == "model_error"
    assert SECRET not in saved and SECRET not in caplog.text and SECRET not in episode.error


def test_the_api_key_never_reaches_trajectories_or_logs(task, scene_source, tmp_path, caplog):
    caplog.set_level(logging.DEBUG)
    with ChatServer(
        [
            error(429, retry_after="0"),
            reply("", [call(1, "ego", 0, 0)]),
            reply("<answer>A</answer>"),
        ]
    ) as server:
        episode = Think3DAgent(make_model(server)).run(task, scene_source)
    assert server.headers[0].get("authorization") == f"Bearer {SECRET}"  # it was sent...
    text = episode.save(tmp_path / "e").read_text()
    assert SECRET not in text and SECRET not in caplog.text  # ...and never written


def test_lazy_reconstruction_happens_once_and_only_when_needed(task):
    from ..recon.test_cache_and_api import FlatBackend

    backend = FlatBackend()
    images = [__import__("numpy").zeros((12, 16, 3), "uint8") + k for k in range(4)]
    source = SceneSource.lazy(images, backend, cache=False)
    script = [
        reply("", [call(1, "ego", 0, 0)]),
        reply("", [call(2, "ego", 10, 0)]),
        reply("<answer>A</answer>"),
    ]
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server)).run(task, source)
    assert backend.calls == 1 and episode.reconstruction["cache_hit"] is False
    direct = SceneSource.lazy(images, backend, cache=False)
    with ChatServer([reply("<answer>A</answer>")]) as server:
        Think3DAgent(make_model(server)).run(task, direct)
    assert backend.calls == 1 and not direct.loaded


def test_no_tools_policy(task, scene_source):
    with ChatServer([reply("<answer>B</answer>")]) as server:
        episode = Think3DAgent(make_model(server), policy=Policy("no-tools")).run(
            task, scene_source
        )
    assert episode.answer.choice == "B" and "tools" not in server.requests[0]
    assert "render_view" not in server.requests[0]["messages"][0]["content"]


def test_fixed_views_are_injected_without_asking(task, scene_source):
    with ChatServer([reply("<answer>B</answer>")]) as server:
        episode = Think3DAgent(make_model(server), policy=Policy("fixed")).run(task, scene_source)
    request = server.requests[0]
    assert "tools" not in request and len(server.requests) == 1
    assert sum(images_in(m) for m in request["messages"]) == 6
    text = dump(request)
    assert "Render 1: camera 1, global, azimuth -45°, elevation 30°" in text
    assert "Render 2: camera 1, global, azimuth 45°, elevation 30°" in text
    assert len(episode.renders) == 2


@pytest.mark.parametrize("name", ["random", "random-uniform"])
def test_random_views_are_seeded(task, scene_source, name):
    def views(seed):
        with ChatServer([reply("<answer>B</answer>")]) as server:
            episode = Think3DAgent(make_model(server), policy=Policy(name, seed=seed)).run(
                task, scene_source
            )
        return [r.args for r in episode.renders]

    assert views(1) == views(1) and views(1) != views(2)
    assert all(1 <= v.camera <= 4 and -90 <= v.elevation <= 90 for v in views(3))


def test_the_papers_random_baseline_draws_distinct_views_from_eight_candidates(task, scene_source):
    from think3d.agent.loop import RANDOM_CANDIDATES

    assert len(set(RANDOM_CANDIDATES)) == 8
    drawn = set()
    for seed in range(12):
        with ChatServer([reply("<answer>B</answer>")]) as server:
            episode = Think3DAgent(make_model(server), policy=Policy("random", seed=seed)).run(
                task, scene_source
            )
        views = [(r.args.mode, r.args.azimuth, r.args.elevation) for r in episode.renders]
        assert len(views) == 2 and len(set(views)) == 2  # without replacement
        drawn |= set(views)
    assert drawn <= set(RANDOM_CANDIDATES) and len(drawn) > 4


def test_self_refine_is_answer_feedback_refinement_with_separate_prompts(task, scene_source):
    script = [
        reply("<answer>A</answer>"),
        reply("Step 2 confused left and right."),
        reply("Refined: <answer>C</answer>"),
    ]
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server), policy=Policy("self-refine")).run(
            task, scene_source
        )
    assert len(server.requests) == 3 and episode.answer.choice == "C"
    assert all("tools" not in r for r in server.requests)
    feedback, refine = server.requests[1]["messages"][-1], server.requests[2]["messages"][-1]
    assert "Give feedback on your previous answer, without answering" in dump(feedback)
    assert "Refine your answer using this feedback" in dump(refine)
    assert "Step 2 confused left and right." in dump(server.requests[2])


def test_self_review_runs_three_review_rounds_without_tools(task, scene_source):
    script = [
        reply("<answer>A</answer>"),
        reply("<answer>B</answer>"),
        reply("On reflection <answer>C</answer>"),
    ]
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server), policy=Policy("self-review")).run(
            task, scene_source
        )
    assert len(server.requests) == 3 and episode.answer.choice == "C"
    assert all("tools" not in r for r in server.requests)
    assert "Review your previous answer" in dump(server.requests[2])
    assert [m["role"] for m in server.requests[2]["messages"]] == [
        "system",
        "user",
        "assistant",
        "user",
        "assistant",
        "user",
    ]


@pytest.mark.parametrize("protocol", ["native", "text"])
def test_image_limit_keeps_originals_and_the_newest_render(task, scene_source, protocol):
    calls = [call(k, "ego", 0, 0) for k in (1, 2, 3)]
    if protocol == "text":
        script = [reply(f"<tool_call>{json.dumps({'name': 'render_view', **c})}</tool_call>")
                  for c in calls]  # fmt: skip
    else:
        script = [reply("", [c]) for c in calls]
    with ChatServer([*script, reply("<answer>A</answer>")]) as server:
        Think3DAgent(make_model(server), max_images=5, protocol=protocol).run(task, scene_source)
    last = server.requests[-1]
    assert sum(images_in(m) for m in last["messages"]) == 5  # 4 inputs + the newest render
    # The dropped renders keep their captions, and the model is told why the image is gone.
    for number in (1, 2):
        assert f"The image of render {number} was removed from this conversation: a request " \
               "holds at most 5 images" in dump(last)  # fmt: skip
    assert "The image of render 3" not in dump(last)
    assert "Render 3" in dump(last["messages"][-2:])


@pytest.mark.parametrize("protocol", ["native", "text"])
def test_unknown_tool_name_is_reported(task, scene_source, protocol):
    if protocol == "native":
        first = reply("", [{"name": "move_camera", "arguments": {}}])
    else:
        first = reply('<tool_call>{"name": "move_camera", "arguments": {}}</tool_call>')
    with ChatServer([first, reply("<answer>A</answer>")]) as server:
        Think3DAgent(make_model(server), protocol=protocol).run(task, scene_source)
    assert "unknown tool 'move_camera'" in dump(server.requests[1])


def test_table3_row1_renders_from_the_scene_frame(task, scene_source):
    from think3d.agent.tools import RENDER_VIEW

    script = [
        reply("", [{"arguments": {"mode": "global", "azimuth": 30, "elevation": 20}}]),
        reply("<answer>A</answer>"),
    ]
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server), tool=RENDER_VIEW.ablated("table3-row1")).run(
            task, scene_source
        )
    assert "camera" not in server.requests[0]["tools"][0]["function"]["parameters"]["properties"]
    assert episode.renders[0].text == (
        "Render 1: default viewpoint, global, azimuth 30°, elevation 20°"
    )
    system = server.requests[0]["messages"][0]["content"]
    assert "ego" not in system and "not to any input camera" in system


def test_servers_that_send_object_arguments_and_no_ids(task, scene_source):
    from ..chat_server import Entry

    odd = reply("")
    odd.body["choices"][0]["message"]["tool_calls"] = [
        {
            "type": "function",
            "function": {
                "name": "render_view",
                "arguments": {"camera": 2, "mode": "ego", "azimuth": 0, "elevation": 0},
            },
        }
    ]
    odd.body["choices"][0]["finish_reason"] = "tool_calls"
    del odd.body["usage"]
    with ChatServer([Entry("reply", body=odd.body), reply("<answer>A</answer>")]) as server:
        episode = Think3DAgent(make_model(server)).run(task, scene_source)
    assert len(episode.renders) == 1 and episode.answer.choice == "A"
    sent = server.requests[1]["messages"][2]["tool_calls"][0]
    assert (
        sent["id"].startswith("call_") and json.loads(sent["function"]["arguments"])["camera"] == 2
    )


def test_a_400_carries_the_servers_message_and_what_to_change(task, scene_source):
    # vLLM's refusal when a request holds more images than --limit-mm-per-prompt; a server
    # that echoes the key must not put it in the error.
    message = f"At most 5 image(s) may be provided in one prompt. (key {SECRET})"
    script = [reply("", [call(1, "global", 30, 0)]), error(400, message=message)]
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server)).run(task, scene_source)
    assert episode.status == "model_error"
    assert "HTTP 400" in episode.error and "At most 5 image(s) may be provided" in episode.error
    assert "the request held 5 images" in episode.error
    assert "--limit-mm-per-prompt" in episode.error and "--max-images" in episode.error
    assert SECRET not in episode.error
