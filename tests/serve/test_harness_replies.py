"""``think3d serve`` replies as harnesses score them: each harness's own prompt goes in, the
backend reasons and answers in tags, and the harness's own extractor (ported in
``harness_extractors``) reads the served content as the answer the episode gave."""

from __future__ import annotations

import json

import pytest

from think3d.serve.reply import requested_form

from ..chat_server import ChatServer, reply
from .harness_extractors import lmms_blink, lmms_mindcube, lmms_vsi, vlmevalkit_exact
from .test_chat_endpoint import client_for, request_messages

BLINK_LMMS = (
    "Note: You only need to respond with A, B without providing any additional information.\n"
    "The images are frames from a video. Is the camera moving left or right when shooting the "
    "video? Select from the following options.\n(A) left\n(B) right"
)
VSI_MCA = (
    "These are frames of a video.\nIf I am standing by the sofa and facing the tv, is the "
    "lamp to my left or right?\nOptions:\nA. left\nB. right\nAnswer with the option's letter "
    "from the given choices directly."
)
VSI_NA = (
    "These are frames of a video.\nHow far is the lamp from the sofa (in meters)?\nPlease "
    "answer the question using a single word or phrase."
)
MINDCUBE = "Based on these images, what is to the left of the sofa? A. a lamp B. a chair C. a table"
VLMEVALKIT = (
    "Question: Where is the red cube?\nOptions:\nA. left\nB. right\nPlease select the correct "
    "answer from the options above."
)


def backend_saying(text: str):
    return lambda body: reply(text)


@pytest.mark.parametrize(
    ("question", "said", "extract", "expected"),
    [
        (BLINK_LMMS, "The objects shift left, so the camera moved right. <answer>B</answer>",
         lmms_blink, "B"),
        (VSI_MCA, "Facing the tv, the lamp is on the right. <answer>B</answer>",
         lambda r: lmms_vsi(r).upper(), "B"),
        (VSI_NA, "About three and a half metres. <answer>3.5</answer>", lmms_vsi, "3.5"),
        (MINDCUBE, "The lamp stands left of the sofa. <answer>A</answer>", lmms_mindcube, "A"),
        (VLMEVALKIT, "B fits: the cube lies right of camera 1 in all images. <answer>B</answer>",
         lambda r: vlmevalkit_exact(r, {"A": "left", "B": "right"}), "B"),
    ],
    ids=["lmms-blink", "lmms-vsi-mca", "lmms-vsi-na", "lmms-mindcube", "vlmevalkit"],
)  # fmt: skip
def test_each_harness_reads_the_served_answer_as_the_episode_gave_it(
    serve, room_images, question, said, extract, expected
):
    # Reasoning before the answer: what the harnesses scored as wrong before --reply answer
    # (MindCube's cascade alone reads a tag-free letter anywhere).
    if extract is not lmms_mindcube:
        assert extract(said) != expected
    with ChatServer(responder=backend_saying(said)) as backend, serve(backend) as url:
        completion = client_for(url).chat.completions.create(
            model="think3d/scripted", messages=request_messages(room_images, question)
        )
    content = completion.choices[0].message.content
    assert extract(content) == expected
    extra = completion.model_extra["think3d"]
    assert extra["final_text"] == said  # everything is kept beside the answer
    # The harness's instruction reached the backend model verbatim, inside the question.
    assert question in json.dumps(backend.requests[0], ensure_ascii=False).replace("\\n", "\n")


@pytest.mark.parametrize("model", ["GPT4o", "GPT4Turbo", "QwenVLMax"])
def test_real_blink_outputs_are_served_as_the_letter_the_episode_read(
    serve, room_images, shared_copy, model
):
    # Real free-form answers (no tags) of three models on BLINK Multi-view: the served letter
    # is the episode's reading, and lmms-eval's leading-letter extractor reads that letter.
    path = shared_copy(f"blink/outputs_{model}_Multi-view_Reasoning.json")
    for item in json.loads(path.read_text())["val"][:4]:
        said = item["full_prediction"]
        with ChatServer(responder=backend_saying(said)) as backend, serve(backend) as url:
            completion = client_for(url).chat.completions.create(
                model="think3d/scripted", messages=request_messages(room_images, BLINK_LMMS)
            )
        content = completion.choices[0].message.content
        read = completion.model_extra["think3d"]["answer"]
        if read is None:
            assert content == said  # nothing recognised: the text itself, not a guess
        else:
            assert content == read and lmms_blink(content) == read


def test_full_reply_sends_the_whole_final_text(room, room_images, tmp_path, monkeypatch):
    from think3d.agent import Think3DAgent
    from think3d.serve.chat_endpoint import ServeSettings, build_app

    from ..agent.conftest import make_model
    from .conftest import RoomBackend, running

    monkeypatch.setenv("THINK3D_CACHE_DIR", str(tmp_path / "cache"))
    said = "Reasoning first. <answer>B</answer>"
    with ChatServer(responder=backend_saying(said)) as backend:
        agent = Think3DAgent(make_model(backend), reconstructor=RoomBackend(room))
        settings = ServeSettings(name="think3d/scripted", out=tmp_path / "runs", reply="full")
        with running(build_app(agent, settings)) as url:
            completion = client_for(url).chat.completions.create(
                model="think3d/scripted", messages=request_messages(room_images, VSI_MCA)
            )
    assert completion.choices[0].message.content == said


@pytest.mark.parametrize(
    ("instruction", "form"),
    [
        ("Answer with the option's letter from the given choices directly.", "letter"),
        ("Note: You only need to respond with A, B, C without providing any additional "
         "information.", "letter"),
        ("Answer with the option letter only.", "letter"),
        ("Please answer with (A) or (B).", "parenthesized"),
        ("Please answer the question using a single word or phrase.", "phrase"),
        ("Answer with a number.", "phrase"),
        ("Is the lamp left or right? (A) left (B) right", None),
        ("Think step by step and put the answer in the end.", None),
    ],
)  # fmt: skip
def test_the_requested_form_is_read_from_the_instruction(instruction, form):
    assert requested_form(instruction) == form
