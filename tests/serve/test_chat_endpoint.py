"""`think3d serve` with the real openai client on loopback, in front of a scripted backend."""

from __future__ import annotations

import base64
import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import openai
import pytest
from hypothesis import given
from hypothesis import strategies as st

from think3d.agent import Think3DAgent
from think3d.errors import InvalidInputError
from think3d.images import encode_image
from think3d.serve.chat_endpoint import ServeSettings, build_app, task_from_request

from ..agent.conftest import make_model
from ..chat_server import ChatServer, error, reply
from ..strategies import JSON_VALUES, fuzz
from .conftest import running


def data_url(image: np.ndarray) -> str:
    return "data:image/png;base64," + base64.b64encode(encode_image(image, "png")).decode()


def request_messages(room_images, question="Where is the red cube? (A) left (B) right"):
    parts = [{"type": "text", "text": question}]
    parts += [{"type": "image_url", "image_url": {"url": data_url(i)}} for i in room_images]
    return [{"role": "user", "content": parts}]


def responder(body):
    if not any(m["role"] == "tool" for m in body["messages"]):
        arguments = {"camera": 1, "mode": "global", "azimuth": 30, "elevation": 20}
        return reply("Let me look.", [{"arguments": arguments}])
    return reply("<answer>B</answer>")


def client_for(url: str) -> openai.OpenAI:
    return openai.OpenAI(api_key="unused", base_url=f"{url}/v1", max_retries=0, timeout=60)


def test_a_whole_episode_with_a_render(serve, room_images, tmp_path: Path):
    with ChatServer(responder=responder) as backend, serve(backend) as url:
        client = client_for(url)
        assert [m.id for m in client.models.list().data] == ["think3d/scripted"]
        raw = client.chat.completions.with_raw_response.create(
            model="think3d/scripted", messages=request_messages(room_images)
        )
        completion = raw.parse()
    # No instruction asks for a form: the body of the final <answer> tag (--reply answer).
    assert completion.choices[0].message.content == "B"
    assert completion.usage.prompt_tokens == 200 and completion.usage.completion_tokens == 40
    trajectory = raw.headers["x-think3d-trajectory"]
    extra = completion.model_extra["think3d"]
    assert extra["trajectory"] == trajectory and extra["renders"] == 1
    saved = json.loads((tmp_path / "runs" / trajectory / "trajectory.json").read_text())
    assert saved["renders"] == 1 and "(A) left (B) right" in saved["task"]["question"]
    # The backend saw the harness's question as written, and all four images.
    first = backend.requests[0]["messages"][1]["content"]
    assert sum(part["type"] == "image_url" for part in first) == 4


@pytest.mark.parametrize(
    "messages",
    [
        [],
        [{"role": "user", "content": [{"type": "image_url", "image_url": {"url": "ftp://x"}}]}],
        [
            {
                "role": "user",
                "content": [{"type": "image_url", "image_url": {"url": "http://x/a.png"}}],
            }
        ],
        [{"role": "user", "content": [{"type": "audio"}]}],
        [{"role": "user", "content": "   "}],
    ],
)
def test_a_bad_request_is_a_400(messages, serve):
    with (
        ChatServer(responder=responder) as backend,
        serve(backend) as url,
        pytest.raises(openai.BadRequestError) as caught,
    ):
        client_for(url).chat.completions.create(model="think3d/scripted", messages=messages)
    assert caught.value.status_code == 400 and caught.value.body["message"]


def test_a_backend_failure_is_a_502(serve, room_images):
    with (
        ChatServer(responder=lambda body: error(500)) as backend,
        serve(backend) as url,
        pytest.raises(openai.InternalServerError) as caught,
    ):
        client_for(url).chat.completions.create(
            model="think3d/scripted", messages=request_messages(room_images)
        )
    assert (
        caught.value.status_code == 502 and "backend model failed" in caught.value.body["message"]
    )


def test_sixteen_concurrent_requests(serve, room_images):
    with ChatServer(responder=responder, delay=0.05) as backend, serve(backend) as url:
        client = client_for(url)

        def ask(k: int):
            return client.chat.completions.with_raw_response.create(
                model="think3d/scripted",
                messages=request_messages(room_images, f"Question {k}? (A) left (B) right"),
            )

        with ThreadPoolExecutor(16) as pool:
            responses = list(pool.map(ask, range(16)))
    contents = [r.parse().choices[0].message.content for r in responses]
    assert contents == ["B"] * 16  # the answer alone (--reply answer)
    assert len({r.headers["x-think3d-trajectory"] for r in responses}) == 16
    assert len(backend.requests) == 32  # two turns each


def test_the_request_shape_lmms_eval_sends(serve, room_images):
    # lmms-eval's openai_compatible_chat: the task's messages (a system turn may come first, text
    # and base64 data-URL image parts), model, max_tokens and temperature.
    messages = [
        {"role": "system", "content": [{"type": "text", "text": "You are a helpful assistant."}]},
        *request_messages(room_images, "Answer with the option's letter. (A) left (B) right"),
    ]
    with ChatServer(responder=responder) as backend, serve(backend) as url:
        completion = client_for(url).chat.completions.create(
            model="think3d/scripted", messages=messages, max_tokens=1024, temperature=0
        )
    # The instruction asks for the letter: the letter alone, as lmms-eval's extractors read it.
    assert completion.choices[0].message.content == "B"
    question = backend.requests[0]["messages"][1]["content"][0]["text"]
    assert "Answer with the option's letter. (A) left (B) right" in question
    assert "helpful assistant" not in json.dumps(backend.requests[0])


near_request = st.fixed_dictionaries(
    {
        "messages": st.lists(
            st.fixed_dictionaries(
                {"role": st.sampled_from(["user", "system", "assistant", "tool"]) | JSON_VALUES},
                optional={
                    "content": JSON_VALUES
                    | st.lists(
                        st.fixed_dictionaries(
                            {"type": st.sampled_from(["text", "image_url", "audio"]) | JSON_VALUES},
                            optional={
                                "text": JSON_VALUES,
                                "image_url": st.fixed_dictionaries(
                                    {
                                        "url": st.sampled_from(
                                            [
                                                "data:image/png;base64,AAAA",
                                                "data:x",
                                                "http://h/a.png",
                                                "file:///etc/passwd",
                                            ]
                                        )
                                        | JSON_VALUES
                                    }
                                )
                                | JSON_VALUES,
                            },
                        )
                        | JSON_VALUES,
                        max_size=3,
                    )
                },
            )
            | JSON_VALUES,
            max_size=3,
        )
        | JSON_VALUES
    }
)


@fuzz(5)
@given(body=near_request | JSON_VALUES)
def test_property_any_request_body_is_a_task_or_a_bad_request(body):
    try:
        task, images = task_from_request(body)
    except InvalidInputError as exc:
        assert str(exc) and "\n" not in str(exc)
    else:
        assert task.question.strip() and len(task.images) == len(images)


def test_an_image_url_that_cannot_be_fetched_is_a_bad_request():
    body = {
        "messages": [
            {
                "role": "user",
                "content": [
                    {"type": "text", "text": "Where?"},
                    {"type": "image_url", "image_url": {"url": "http://127.0.0.1:9/a.png"}},
                ],
            }
        ]
    }
    with pytest.raises(InvalidInputError, match="could not fetch an image URL"):
        task_from_request(body, fetch_urls=True, allow_private=True)
    # Without the opt-in, a loopback address is not fetched at all (other local services).
    with pytest.raises(InvalidInputError, match=r"non-public address.*--fetch-urls-allow-private"):
        task_from_request(body, fetch_urls=True)


class FailingBackend:
    """Needs two images, as DA3 or COLMAP do: one image fails to reconstruct."""

    name = "needs-two"
    weights_id = "none"

    def reconstruct(self, images, settings, progress=None):
        from think3d.errors import ReconstructionError

        raise ReconstructionError("needs at least 2 images, got 1")


def test_a_failed_reconstruction_is_a_json_error_naming_the_saved_trajectory(
    room_images, tmp_path: Path, monkeypatch
):
    import urllib.error
    import urllib.request

    monkeypatch.setenv("THINK3D_CACHE_DIR", str(tmp_path / "cache"))
    with ChatServer(responder=responder) as backend:
        agent = Think3DAgent(make_model(backend, attempts=1), reconstructor=FailingBackend())
        settings = ServeSettings(name="think3d/scripted", out=tmp_path / "runs")
        with running(build_app(agent, settings)) as url:
            request = urllib.request.Request(
                f"{url}/v1/chat/completions",
                data=json.dumps(
                    {"model": "x", "messages": request_messages(room_images[:1])}
                ).encode(),
                headers={"Content-Type": "application/json"},
            )
            with pytest.raises(urllib.error.HTTPError) as caught:
                urllib.request.urlopen(request, timeout=30)
    answer = caught.value
    assert answer.code == 422 and answer.headers["content-type"] == "application/json"
    body = json.loads(answer.read())
    answer.close()
    assert "needs at least 2 images" in body["error"]["message"]
    trajectory = body["think3d"]["trajectory"]
    saved = json.loads((tmp_path / "runs" / trajectory / "trajectory.json").read_text())
    assert saved["status"] == "error" and "needs at least 2 images" in saved["error"]


def test_the_decoded_pixels_of_a_request_are_bounded_together(monkeypatch):
    import io

    from PIL import Image

    import think3d.serve.chat_endpoint as endpoint

    monkeypatch.setattr(endpoint, "MAX_REQUEST_PIXELS", 1_000_000)
    buffer = io.BytesIO()
    Image.new("1", (800, 800)).save(buffer, "PNG")  # 1-bit: a few hundred bytes, 640k pixels
    url = "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode()
    parts = [{"type": "text", "text": "Where?"}]
    parts += [{"type": "image_url", "image_url": {"url": url}}] * 3
    with pytest.raises(InvalidInputError, match="MAX_REQUEST_PIXELS"):
        task_from_request({"messages": [{"role": "user", "content": parts}]})
    _, images = task_from_request({"messages": [{"role": "user", "content": parts[:2]}]})
    assert len(images) == 1


def test_a_trickling_image_url_is_cut_at_the_total_deadline(monkeypatch):
    import http.server
    import threading
    import time

    import think3d.serve.chat_endpoint as endpoint

    class Trickle(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Length", "100000")
            self.end_headers()
            for _ in range(100):  # a byte every 0.1 s: each read succeeds, the whole never ends
                try:
                    self.wfile.write(b"x")
                    self.wfile.flush()
                except OSError:
                    return
                time.sleep(0.1)

        def log_message(self, *args):
            pass

    monkeypatch.setattr(endpoint, "URL_FETCH_SECONDS", 1.0)
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Trickle)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{server.server_address[1]}/a.png"
    started = time.monotonic()
    try:
        with pytest.raises(InvalidInputError, match="took over 1 s"):
            endpoint._fetch(url, allow_private=True)
    finally:
        server.shutdown()
        server.server_close()
    assert time.monotonic() - started < 6


def test_a_client_that_disconnects_mid_body_is_no_traceback_and_others_go_on(
    serve, room_images, caplog, capfd
):
    import socket
    import time
    from urllib.parse import urlsplit

    with ChatServer(responder=responder) as backend, serve(backend) as url:
        address = urlsplit(url)
        with socket.create_connection((address.hostname, address.port)) as connection:
            connection.sendall(
                b"POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\n"
                b'Content-Type: application/json\r\nContent-Length: 100000\r\n\r\n{"mess'
            )
        client = client_for(url)
        completion = client.chat.completions.create(
            model="think3d/scripted", messages=request_messages(room_images)
        )
        time.sleep(0.5)  # the server has seen the disconnect by now
    assert completion.choices[0].message.content == "B"
    logged = caplog.text + capfd.readouterr().err  # uvicorn's own loggers write to stderr
    assert "Traceback" not in logged and "ClientDisconnect" not in logged


def test_serve_runs_code_cells_in_a_kernel_per_episode(room, room_images, tmp_path, monkeypatch):
    """`think3d serve --tools code`: each request's episode has its own kernel (here the plain
    subprocess: the sandbox has its own tests), ended with the episode."""
    from .conftest import RoomBackend

    monkeypatch.setenv("THINK3D_CACHE_DIR", str(tmp_path / "cache"))

    def code_responder(body):
        if not any(m["role"] == "tool" for m in body["messages"]):
            code = "n = len(scene.points)\nprint('points', n)"
            return reply("", [{"name": "run_python", "arguments": {"code": code}}])
        return reply("<answer>B</answer>")

    with ChatServer(responder=code_responder) as backend:
        agent = Think3DAgent(
            make_model(backend, attempts=2),
            reconstructor=RoomBackend(room),
            tools=("render_view", "run_python"),
            code_sandbox="none",
        )
        settings = ServeSettings(name="think3d/scripted", out=tmp_path / "runs")
        with running(build_app(agent, settings)) as url:
            client = client_for(url)
            answers = [
                client.chat.completions.create(
                    model="think3d/scripted", messages=request_messages(room_images)
                )
                .choices[0]
                .message.content
                for _ in range(2)
            ]
        told = [m for r in backend.requests for m in r["messages"] if m["role"] == "tool"]
    assert answers == ["B", "B"]
    assert [m["content"] for m in told] == [f"points {room.num_points}"] * 2
