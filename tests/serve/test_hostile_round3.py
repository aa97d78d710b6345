"""`think3d serve` against round 3's hostile inputs: credentials a backend repeats, text that
freezes a parser, lone surrogates, answers that read as a letter, an unwritable --out."""

from __future__ import annotations

import base64
import json
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import openai
import pytest

from think3d.agent import Think3DAgent
from think3d.models.openai_chat import OpenAIChatModel
from think3d.models.retry import RetryPolicy
from think3d.serve.chat_endpoint import ServeSettings, build_app, task_from_request
from think3d.serve.reply import requested_form

from ..agent.conftest import make_model
from ..chat_server import ChatServer, raw, reply
from .conftest import RoomBackend, running
from .test_chat_endpoint import request_messages

URL_KEY = "sk-url-password-7f3e9a"


class _Response:
    def __init__(self, status_code: int, text: str) -> None:
        self.status_code, self.text = status_code, text

    def json(self):
        return json.loads(self.text)


def _http(method: str, url: str, body: bytes | None = None, timeout: float = 60) -> _Response:
    request = urllib.request.Request(url, data=body, method=method,
                                     headers={"content-type": "application/json"})  # fmt: skip
    try:
        with urllib.request.urlopen(request, timeout=timeout) as answer:
            return _Response(answer.status, answer.read().decode())
    except urllib.error.HTTPError as exc:
        return _Response(exc.code, exc.read().decode())


def _post(url: str, payload: object | None = None, content: str | None = None) -> _Response:
    data = content if content is not None else json.dumps(payload)
    return _http("POST", f"{url}/v1/chat/completions", data.encode("utf-8"))


def _echoing(server_box: list[ChatServer]):
    """A backend that answers 401 and repeats the credentials it received, decoded too."""

    def respond(body):
        header = server_box[0].headers[-1].get("Authorization", "")
        basic = header.startswith("Basic")
        decoded = base64.b64decode(header.split()[-1]).decode() if basic else ""
        message = f"invalid credentials {decoded!r} (header {header!r}) for {URL_KEY}"
        return raw(json.dumps({"error": {"message": message}}), status=401)

    return respond


def test_a_key_in_the_model_url_never_leaves(room, room_images, tmp_path: Path):
    box: list[ChatServer] = []
    with ChatServer(responder=_echoing(box)) as backend:
        box.append(backend)
        url = backend.base_url.replace("http://", f"http://user:{URL_KEY}@")
        client = openai.OpenAI(api_key="EMPTY", base_url=url, timeout=5, max_retries=0)
        model = OpenAIChatModel(client, "m", retry=RetryPolicy(max_attempts=1))
        agent = Think3DAgent(model, reconstructor=RoomBackend(room))
        settings = ServeSettings(name="think3d/m", out=tmp_path / "runs")
        with running(build_app(agent, settings)) as served:
            response = _post(served, {"model": "m", "messages": request_messages(room_images)})
    assert backend.headers[0]["Authorization"].startswith("Basic")  # it did send the key
    assert response.status_code == 502
    assert URL_KEY not in response.text and "invalid credentials" in response.text
    assert base64.b64encode(f"user:{URL_KEY}".encode()).decode() not in response.text
    saved = list((tmp_path / "runs").rglob("*.json"))
    assert saved and all(URL_KEY not in f.read_text() for f in saved)


def test_an_unanswerable_question_never_freezes_the_server(room_images):
    # Quadratic before: "answers" * 5,000 took 2.6 s, "answer" * 20,000 took 35 s.
    for text in ("answer" * 20_000, "a" * 120_000, "answer with " + "A," * 60_000):
        started = time.perf_counter()
        assert requested_form(text) is None
        assert time.perf_counter() - started < 2.0


def test_models_answer_while_an_episode_reads_a_huge_question(serve, room_images):
    question = "answer" * 20_000 + " (A) left (B) right"
    backend = ChatServer(responder=lambda body: reply("<answer>B</answer>"))
    with backend, serve(backend) as url:
        done = threading.Event()

        def ask() -> None:
            _post(url, {"model": "x", "messages": request_messages(room_images, question)})
            done.set()

        threading.Thread(target=ask, daemon=True).start()
        time.sleep(0.3)
        started = time.perf_counter()
        assert _http("GET", f"{url}/v1/models", timeout=30).status_code == 200
        assert time.perf_counter() - started < 2.0
        assert done.wait(60)


@pytest.mark.parametrize(
    ("answer", "served"),
    [
        ("<answer>Ｂ</answer>", "B"),
        ("<answer>\u200bB\u200b</answer>", "B"),
        ("<answer>right</answer>", "B"),
        ("I looked. <answer>(B) right</answer>", "B"),
    ],
)
def test_what_reads_as_b_is_served_as_b(serve, room_images, answer, served):
    with ChatServer(responder=lambda body: reply(answer)) as backend, serve(backend) as url:
        response = _post(url, {"model": "x", "messages": request_messages(room_images)})
    assert response.status_code == 200
    assert response.json()["choices"][0]["message"]["content"] == served


def test_the_options_a_question_lists_are_the_tasks(room_images):
    question = "Answer with the letter.\n(A) left\n(B) right"
    body = {"messages": request_messages(room_images, question)}
    task, _ = task_from_request(body)
    assert dict(task.options) == {"A": "left", "B": "right"} and task.options_in_question


@pytest.mark.parametrize("where", ["question", "reply", "locate"])
def test_a_lone_surrogate_is_plain_text(serve, room_images, tmp_path, where):
    question = "Where is it?\ud800 (A) left (B) right" if where == "question" else None
    calls = [{"name": "render_view", "arguments": '{"camera": 1, "mode": "\ud800"}'}]

    def respond(body):
        if where == "locate" and not any(m["role"] == "tool" for m in body["messages"]):
            return reply("look", calls)
        return reply("<answer>B</answer> \ud800" if where == "reply" else "<answer>B</answer>")

    messages = request_messages(room_images, question or "Where? (A) left (B) right")
    # The JSON as a harness sends it: the surrogate escaped (legal JSON).
    payload = json.dumps({"model": "x", "messages": messages})
    with ChatServer(responder=respond) as backend, serve(backend) as url:
        response = _post(url, content=payload)
    assert response.status_code == 200, response.text
    assert response.json()["choices"][0]["message"]["content"] == "B"
    for saved in (tmp_path / "runs").rglob("trajectory.json"):
        json.loads(saved.read_text(encoding="utf-8"))  # valid UTF-8, valid JSON


def test_out_under_a_regular_file_is_refused_at_start(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from think3d.cli import app

    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = CliRunner().invoke(app, ["serve", "--model", "openai:m@http://127.0.0.1:9/v1",
                                      "--out", str(blocker / "runs")])  # fmt: skip
    assert result.exit_code != 0
    assert "--out" in str(result.exception) + result.output


def test_a_failing_save_is_an_openai_error_without_a_traceback(room, room_images, tmp_path,
                                                               caplog):  # fmt: skip
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with ChatServer(responder=lambda body: reply("<answer>B</answer>")) as backend:
        agent = Think3DAgent(make_model(backend), reconstructor=RoomBackend(room))
        settings = ServeSettings(name="think3d/m", out=blocker / "runs")
        with running(build_app(agent, settings)) as url:
            response = _post(url, {"model": "x", "messages": request_messages(room_images)})
    assert response.status_code == 500
    assert "--out" in response.json()["error"]["message"]
    assert not any(record.exc_info for record in caplog.records)
