"""Round 3's hostile inputs outside serve, MCP and the viewer: harness files for ``score
--from``, thread counts, an image limit the inputs reach, a lone surrogate in ``ask`` and
``eval``, and the redaction of registered credentials."""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import pytest

from think3d.bench.harness_files import read_predictions
from think3d.errors import InvalidInputError

from .agent.conftest import room, room_images  # noqa: F401  (fixtures, registered by import)
from .chat_server import ChatServer, reply
from .test_cli import think3d

HEADER = "index\tquestion\tA\tB\tanswer\tprediction\n"


@pytest.mark.parametrize(
    ("body", "says"),
    [
        ('1\tq\tl\tr\tA\t"runaway\n2\tq\tl\tr\tB\tB\n', "quote"),
        (b"1\tq\tl\tr\tA\tB\n".replace(b"B\n", b"\xe9\n"), "2: not UTF-8"),
    ],
)
def test_a_hostile_table_is_an_input_error_naming_the_line(tmp_path, body, says):
    table = tmp_path / "m_BLINK.tsv"
    table.write_bytes(HEADER.encode() + (body if isinstance(body, bytes) else body.encode()))
    with pytest.raises(InvalidInputError, match=says) as caught:
        read_predictions(table, "vlmevalkit")
    assert str(table) in str(caught.value)


def test_a_huge_cell_is_read(tmp_path):
    table = tmp_path / "m_BLINK.tsv"
    table.write_text(HEADER + "1\tq\tl\tr\tA\t" + "B" * 200_000 + "\n")
    (line,) = read_predictions(table, "vlmevalkit")
    assert len(line["output"]) == 200_000


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="FIFOs are POSIX")
def test_a_fifo_table_never_hangs(tmp_path):
    fifo = tmp_path / "m_BLINK.tsv"
    os.mkfifo(fifo)
    outcome: list[BaseException | None] = []

    def read() -> None:
        try:
            read_predictions(fifo, "vlmevalkit")
            outcome.append(None)
        except BaseException as exc:
            outcome.append(exc)

    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    thread.join(10)
    if thread.is_alive():  # unblock the reader before failing
        with open(fifo, "w"):
            pass
        pytest.fail("reading a FIFO blocked")
    assert isinstance(outcome[0], InvalidInputError) and "FIFO" in str(outcome[0])


def test_score_from_a_hostile_table_is_a_one_line_error(tmp_path):
    table = tmp_path / "m_BLINK.tsv"
    table.write_bytes(HEADER.encode() + b"1\tq\tl\tr\tA\t\xff\n")
    result = think3d("score", str(table), "--benchmark", "blink", "--from", "vlmevalkit",
                     cwd=tmp_path)  # fmt: skip
    assert result.returncode == 2 and "internal error" not in result.stderr
    assert "not UTF-8" in result.stderr and "Traceback" not in result.stderr


def test_a_long_lmms_eval_prompt_is_read_in_linear_time(tmp_path):
    line = {"doc_id": 0, "target": "(A)", "filtered_resps": ["A"],
            "input": "C. x\n" * 60_000 + "(A) left\n(B) right"}  # fmt: skip
    samples = tmp_path / "samples_blink.jsonl"
    samples.write_text(json.dumps(line) + "\n")
    started = time.perf_counter()
    (read,) = read_predictions(samples, "lmms-eval")
    assert time.perf_counter() - started < 5.0  # 300 kB: over 30 s before
    assert read["options"] == {"A": "left", "B": "right"}


@pytest.mark.parametrize("value", ["²", "٣", "1e3", "-1", "0", " ", "9" * 30])
def test_thread_counts_from_the_environment_are_checked(monkeypatch, value):
    from think3d.threads import default_threads

    monkeypatch.setenv("THINK3D_THREADS", value)
    with pytest.raises(InvalidInputError, match="THINK3D_THREADS"):
        default_threads()


def test_thread_counts_are_bounded_by_the_cpus():
    from think3d.threads import check_threads, limit_threads, max_threads

    assert check_threads(max_threads()) == max_threads()
    with pytest.raises(InvalidInputError, match="CPUs"):
        limit_threads(1_000_000_000)
    with pytest.raises(InvalidInputError, match="CPUs"):
        check_threads(max_threads() + 1)


def test_colmap_threads_are_bounded(tmp_path):
    pytest.importorskip("pycolmap")
    from think3d.recon.colmap import ColmapReconstructor

    with pytest.raises(InvalidInputError, match="CPUs"):
        ColmapReconstructor(threads=1_000_000_000)
    assert ColmapReconstructor(threads=-1).threads == -1


def test_an_image_limit_the_inputs_reach_is_refused(room_images_task):
    from think3d.agent import Policy, SceneSource, Think3DAgent

    from .agent.conftest import make_model

    task, scene = room_images_task
    with ChatServer([reply("<answer>A</answer>")] * 3) as server:
        refused = Think3DAgent(make_model(server), max_images=4).run(task, SceneSource.fixed(scene))
        asked = len(server.requests)
        no_tools = Think3DAgent(make_model(server), max_images=4, policy=Policy("no-tools"))
        allowed = no_tools.run(task, SceneSource.fixed(scene))
    assert refused.status == "error" and "--max-images 5" in refused.error
    assert asked == 0  # refused before any request, not with 5 images in one
    assert allowed.status == "answered"  # no render: the 4 inputs fit


@pytest.fixture
def room_images_task(room, room_images):  # noqa: F811
    from think3d.agent import Task

    return Task.from_images(room_images, "Where? (A) left (B) right"), room


def test_ask_takes_a_lone_surrogate(tmp_path, room):  # noqa: F811
    scene = room.save(tmp_path / "room.npz")
    images = [str(tmp_path / f"image_{k}.png") for k in range(1, 5)]
    from think3d.images import save_image
    from think3d.render import render_view

    for k, path in enumerate(images, start=1):
        save_image(render_view(room, k, "ego", 0.0, 0.0, 64).image, path)
    with ChatServer(responder=lambda body: reply("<answer>A</answer> \ud800")) as server:
        result = think3d(
            # Undecodable bytes on a command line arrive as lone surrogates (surrogateescape).
            "ask", *images, "--scene", str(scene), "--question", os.fsdecode(b"Which?\xff"),
            "--option", os.fsdecode(b"left\xfe"), "--option", "right",
            "--model", f"openai:m@{server.base_url}", "--out", str(tmp_path / "ask"),
            cwd=tmp_path,
        )  # fmt: skip
    assert result.returncode == 0, result.stderr
    saved = json.loads((tmp_path / "ask" / "trajectory.json").read_text(encoding="utf-8"))
    assert "\ufffd" in saved["task"]["question"]


def test_registered_credentials_are_redacted_everywhere():
    import base64

    from think3d._redact import redact_text, register_url_credentials

    register_url_credentials("http://alice:pa%24%24word-1234@example.test/v1?api_key=qk-99887766")
    said = (
        "401: bad user alice:pa$$word-1234 / Basic "
        + base64.b64encode(b"alice:pa$$word-1234").decode()
        + " / pa%24%24word-1234 / qk-99887766"
    )
    cleaned = redact_text(said)
    for secret in ("pa$$word-1234", "pa%24%24word-1234", "qk-99887766",
                   base64.b64encode(b"alice:pa$$word-1234").decode()):  # fmt: skip
        assert secret not in cleaned
    register_url_credentials("http://tok-only-user-5551212@example.test/v1")
    lone = base64.b64encode(b"tok-only-user-5551212:").decode()
    assert redact_text(f"Basic {lone} for tok-only-user-5551212") == "Basic *** for ***"
    assert redact_text("EMPTY and none stay") == "EMPTY and none stay"
    from think3d._redact import register_secret

    register_secret("test")  # a toy key: the whole process's files would lose every "test"
    assert redact_text("/tmp/pytest-of-root/x") == "/tmp/pytest-of-root/x"


def test_redaction_takes_linear_time():
    from think3d._redact import redact_text

    for text in ("a" * 200_000, "?key" * 50_000, "a://" * 50_000, "&a" * 100_000 + "="):
        started = time.perf_counter()
        redact_text(text)
        assert time.perf_counter() - started < 1.0  # quadratic before: minutes


def test_files_are_written_through_the_redaction(tmp_path):
    from think3d._io import atomic_write_json, atomic_write_text
    from think3d._redact import register_secret

    register_secret("sk-written-key-3141")
    atomic_write_json(tmp_path / "a.json", {"error": "echoed sk-written-key-3141", "n": 1})
    atomic_write_text(tmp_path / "b.md", "key sk-written-key-3141 \ud800")
    assert "sk-written" not in (tmp_path / "a.json").read_text()
    assert json.loads((tmp_path / "a.json").read_text())["n"] == 1
    assert (tmp_path / "b.md").read_text(encoding="utf-8") == "key *** \ufffd"


# -- the property campaign over round 3's surfaces (``python -m tests.campaign`` runs it longer)

from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from .strategies import fuzz  # noqa: E402

TABLE_PIECES = st.sampled_from(
    ["\t", "\n", "\r\n", '"', "A", "B", "index", "prediction", "answer", "\x00", "é", "Ｂ", ","]
)


@fuzz(scale=2)
@given(
    pieces=st.lists(TABLE_PIECES | st.text(max_size=8), max_size=40),
    raw=st.binary(max_size=40),
    suffix=st.sampled_from([".tsv", ".csv", ".jsonl"]),
)
def test_any_harness_file_is_lines_or_an_input_error(tmp_path_factory, pieces, raw, suffix):
    folder = tmp_path_factory.mktemp("harness")
    path = folder / f"m_BLINK{suffix}"
    path.write_bytes(HEADER.encode() + "".join(pieces).encode("utf-8", "replace") + raw)
    source = "lmms-eval" if suffix == ".jsonl" else "vlmevalkit"
    try:
        lines = read_predictions(path, source)
    except InvalidInputError as exc:
        assert len(str(exc)) < 4_000
        return
    assert all(isinstance(line, dict) for line in lines)


@fuzz(scale=2)
@given(text=st.text(max_size=200) | st.sampled_from(['<img src="http://x/y">', "![a](b)", "`x`"]))
def test_the_viewer_shows_any_text_as_text(text):
    from think3d.viz.viewer import plain

    shown = plain(text)
    assert "<" not in shown and ">" not in shown
    assert "](" not in shown.replace("\\](", "")  # no link or image syntax survives


@fuzz(scale=2)
@given(
    fragments=st.lists(
        st.sampled_from(
            [
                "answer",
                "respond",
                " with ",
                "(A)",
                " or ",
                "letter",
                "A, ",
                "\n",
                "single word",
                "x" * 50,
                " ",
            ]
        ),
        max_size=400,
    )
)
def test_reading_the_answer_form_is_fast_on_any_instruction(fragments):
    from think3d.serve.reply import requested_form

    text = "".join(fragments) * 10
    started = time.perf_counter()
    requested_form(text)
    assert time.perf_counter() - started < 1.0


@fuzz(scale=1)
@given(data=st.data())
def test_a_compiled_module_other_than_its_build_is_never_loaded(tmp_path_factory, data):
    from think3d import _aot

    path = _aot.module_path()
    if path is None or not path.is_file() or not _aot._digest_path(path).is_file():
        pytest.skip("no compiled module built here (think3d warmup)")
    real = path.read_bytes()
    cut = data.draw(st.integers(0, len(real) - 1), label="cut")
    flip = data.draw(st.none() | st.integers(0, len(real) - 1), label="flip")
    changed = bytearray(real[:cut] if flip is None else real)
    if flip is not None:
        changed[flip] ^= data.draw(st.integers(1, 255), label="xor")
    folder = tmp_path_factory.mktemp("kernels")
    copy = folder / path.name
    copy.write_bytes(bytes(changed))
    _aot._digest_path(copy).write_text(_aot._digest_path(path).read_text())
    assert _aot._load(copy) is None  # refused before it is mapped: no SIGBUS, no foreign code


def test_eval_records_an_item_with_a_lone_surrogate(tmp_path):
    from think3d.agent import Policy, Think3DAgent
    from think3d.bench.results import read_results
    from think3d.bench.runner import run_eval
    from think3d.bench.samples import Sample

    from .agent.conftest import make_model
    from .bench.fixtures import png_bytes

    images = []
    for k in range(2):
        images.append(str(tmp_path / f"i{k}.png"))
        Path(images[-1]).write_bytes(png_bytes(k))
    options = {"A": "left\udcff", "B": "right"}
    sample = Sample(id="among_\ud800", images=tuple(images), question="Left or right?\ud800",
                    options=options, answer="B", category="among")  # fmt: skip
    with ChatServer(responder=lambda body: reply("<answer>B</answer>\ud800")) as server:
        agent = Think3DAgent(make_model(server), policy=Policy("no-tools"))
        rows = run_eval([sample], agent, tmp_path / "run", settings={"note": "x\ud800"})
    assert [r.status for r in rows] == ["answered"]
    again = read_results(tmp_path / "run")
    assert [(r.status, r.correct) for r in again] == [("answered", True)]
    with ChatServer(responder=lambda body: reply("<answer>B</answer>")) as server:
        agent = Think3DAgent(make_model(server), policy=Policy("no-tools"))
        assert run_eval([sample], agent, tmp_path / "run") == []  # resumed: nothing to redo
        assert server.requests == []
    for written in (tmp_path / "run").rglob("*.json*"):
        written.read_text(encoding="utf-8")  # valid UTF-8 everywhere


def test_every_log_record_is_redacted_whatever_its_logger(caplog):
    import logging

    from think3d._redact import register_secret

    register_secret("sk-logged-key-2718281")
    with caplog.at_level(logging.INFO):
        logging.getLogger("think3d.bench.runner").warning(
            "failed: %s", "echo sk-logged-key-2718281"
        )
        logging.getLogger("uvicorn.error").info("sk-logged-key-2718281 in a message")
        try:
            raise ValueError("sk-logged-key-2718281")
        except ValueError:
            logging.getLogger("mcp.server").exception("a crash")
    assert "sk-logged" not in caplog.text
    assert caplog.text.count("***") >= 3


def test_text_that_looks_like_console_markup_is_printed_as_it_is(tmp_path):
    # rich reads "[/x]" as a closing tag: an error naming such a file was a MarkupError
    # traceback instead of the one error line.
    result = think3d("info", "[/oops][link=http://x]y.npz", cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and "[/oops]" in result.stderr
