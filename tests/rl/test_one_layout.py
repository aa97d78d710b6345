"""One observation layout for training and evaluation.

A whole episode runs twice with the same scripted replies (the paper's three renders; and the
spatial tool set's renders, a camera_pose and a map): through the real
``train()`` (TRL's rollout loop, the RL environment, TRL's Qwen3-VL chat template, a tiny random
Qwen3-VL whose decoding is forced) and through the agent loop against a real HTTP server. What
the model sees must be the same, message by message:

* text protocol: the token text of the last rollout turn (prompt + completion, decoded) equals
  evaluation's last request rendered by the same chat template, with the same reply appended;
* native protocol: evaluation's messages are RL's conversation under the one rule the APIs
  impose (a tool message holds text only, so a turn's images follow in one user message).
"""

from __future__ import annotations

import json
import re
from typing import ClassVar

import numpy as np
import pytest

trl = pytest.importorskip("trl")

import torch  # noqa: E402

from think3d.agent import SceneSource, Think3DAgent  # noqa: E402
from think3d.agent.episode import Task  # noqa: E402
from think3d.images import decode_image  # noqa: E402
from think3d.rl.config import RLConfig  # noqa: E402
from think3d.rl.data import read_rows  # noqa: E402
from think3d.rl.train import train  # noqa: E402
from think3d.scene import load_scene  # noqa: E402

from ..agent.conftest import make_model  # noqa: E402
from ..chat_server import ChatServer, reply  # noqa: E402
from .test_train import scene_rows, scripted_tiny_qwen  # noqa: E402

pytestmark = [
    pytest.mark.filterwarnings("ignore::FutureWarning"),
    pytest.mark.filterwarnings("ignore:.*experimental.*"),
]

CASES = {
    "think3d": [
        ("render_view", {"camera": 1, "mode": "global", "azimuth": 30, "elevation": 20}),
        ("render_view", {"camera": 2, "mode": "ego", "azimuth": -45, "elevation": 0}),
        ("render_view", {"camera": 1, "mode": "global", "azimuth": 0, "elevation": 90}),
    ],
    # A text tool (no image: no user message in native) between the images; the map is the
    # K-th image, so its caption tells the model to answer.
    "spatial": [
        ("render_view", {"camera": 1, "mode": "global", "azimuth": 30, "elevation": 20}),
        ("camera_pose", {"camera": 2, "relative_to": 1}),
        ("render_view", {"camera": 2, "mode": "ego", "azimuth": -45, "elevation": 0}),
        ("top_down_map", {}),
    ],
}
ANSWER = "Seen from above, it is on the right. <answer>B</answer>"
PAD = re.compile(r"(<\|image_pad\|>)+")


def script(calls) -> list[str]:
    return [
        f'<tool_call>\n{{"name": "{name}", "arguments": {json.dumps(arguments)}}}\n</tool_call>'
        for name, arguments in calls
    ] + [ANSWER]


class Forced:
    """Every row writes its script's turn, the turn read from the prompt (tool responses so
    far)."""

    def __init__(self, tokenizer, texts: list[str]) -> None:
        self.tokenizer = tokenizer
        self.scripts = [tokenizer.encode(t, add_special_tokens=False) for t in texts]
        self.eos = tokenizer.convert_tokens_to_ids("<|im_end|>")

    def processor(self):
        state = {"start": None, "turn": 0}

        def force(input_ids: torch.Tensor, scores: torch.Tensor) -> torch.Tensor:
            if state["start"] is None:
                state["start"] = input_ids.shape[1]
                state["turn"] = self.tokenizer.decode(input_ids[0]).count("<tool_response>")
            position = input_ids.shape[1] - state["start"]
            script = self.scripts[state["turn"]]
            forced = torch.full_like(scores, float("-inf"))
            forced[:, script[position] if position < len(script) else self.eos] = 0.0
            return forced

        return force


class Recording(trl.GRPOTrainer):
    batches: ClassVar[list] = []
    conversations: ClassVar[list] = []
    schemas: ClassVar[list] = []

    def _calculate_rewards(self, inputs, prompts, completions, completion_ids_list):
        Recording.conversations.append((prompts, completions))
        Recording.schemas.append(dict(self._env_tools))
        return super()._calculate_rewards(inputs, prompts, completions, completion_ids_list)

    def _generate_and_score_completions(self, inputs):
        output = super()._generate_and_score_completions(inputs)
        Recording.batches.append(output)
        return output


@pytest.fixture(scope="module", params=list(CASES))
def rollout(request, tmp_path_factory):
    """One real GRPO step whose two rollouts both follow the case's script; the tokenizer,
    the data, the config and the calls."""
    calls = CASES[request.param]
    folder = tmp_path_factory.mktemp("layout")
    policy, tokenizer, model_dir = scripted_tiny_qwen(
        folder, lambda tokenizer: Forced(tokenizer, script(calls))
    )
    scene_rows(folder, count=1)
    config = RLConfig(
        model=str(model_dir),
        data=str(folder / "train.jsonl"),
        output_dir=str(folder / "out"),
        num_generations=2,
        global_batch_size=2,
        gradient_accumulation_steps=1,
        max_steps=1,
        bf16=False,
        max_completion_length=6000,
        render_size=64,
        view_preset="paper",
        tool_set=request.param,
        extra={"use_cpu": True},
    )
    Recording.batches, Recording.conversations, Recording.schemas = [], [], []
    train(config, trainer_class=Recording, model=policy)
    return tokenizer, read_rows(config.data)[0], config, calls


def _evaluate(row, config, calls, protocol: str):
    """The same episode through the agent loop: the server's requests and the episode."""
    if protocol == "native":
        replies = [reply("", [{"name": name, "arguments": a}]) for name, a in calls]
        replies.append(reply(ANSWER))
    else:
        replies = [reply(text) for text in script(calls)]
    task = Task.from_images(list(row["images"]), row["question"], row["options"], id=row["id"])
    with ChatServer(replies) as server:
        agent = Think3DAgent(
            make_model(server),
            protocol=protocol,
            max_renders=config.max_renders,
            render_size=config.render_size,
            tool=config.tool(),
            tools=config.toolset().names,
            max_tool_calls=config.max_tool_calls,
        )
        episode = agent.run(task, SceneSource.fixed(load_scene(row["scene"])))
    return server.requests, episode


def _template_messages(wire: list[dict]) -> list[dict]:
    """OpenAI wire messages as a chat template receives them (what vLLM does with them)."""
    messages = []
    for message in wire:
        content = message.get("content")
        if isinstance(content, list):
            content = [
                {"type": "image"} if part["type"] == "image_url" else part for part in content
            ]
        messages.append({"role": message["role"], "content": content})
    return messages


def _turns(text: str) -> list[str]:
    return [turn for turn in PAD.sub("<|image_pad|>", text).split("<|im_start|>") if turn]


def test_text_protocol_is_token_identical_to_the_rl_rollout(rollout):
    tokenizer, row, config, calls = rollout
    requests, episode = _evaluate(row, config, calls, "text")
    assert len(episode.renders) == 3 and episode.answer.choice == "B"
    batch = Recording.batches[0]
    ids = torch.cat([batch["prompt_ids"][0], batch["completion_ids"][0]])
    mask = torch.cat([batch["prompt_mask"][0], batch["completion_mask"][0]]).bool()
    trained = tokenizer.decode(ids[mask])
    evaluated = (
        tokenizer.apply_chat_template(
            _template_messages(requests[-1]["messages"]), tokenize=False, add_generation_prompt=True
        )
        + ANSWER
        + "<|im_end|>"
    )
    rl_turns, eval_turns = _turns(trained), _turns(evaluated)
    # system, task, (call, result) per call, answer
    assert len(rl_turns) == len(eval_turns) == 2 + 2 * len(calls) + 1
    for number, (rl_turn, eval_turn) in enumerate(zip(rl_turns, eval_turns, strict=True)):
        assert rl_turn == eval_turn, f"turn {number} differs"
    # The K-th caption tells the model to answer, in both.
    assert "You have used all 3 renders" in rl_turns[-2]


def test_native_protocol_is_the_rl_conversation_with_images_moved_out_of_tool_messages(rollout):
    _, row, config, calls = rollout
    requests, episode = _evaluate(row, config, calls, "native")
    assert len(episode.renders) == 3 and episode.answer.choice == "B"
    prompts, completions = Recording.conversations[0]
    conversation = [*prompts[0], *completions[0]]
    # The one rule: a tool message keeps its text; the turn's images follow in a user message.
    expected: list[tuple[str, list]] = []
    for message in conversation[:-1]:  # the last is the answer, which no request holds
        content = message["content"]
        parts = content if isinstance(content, list) else [{"type": "text", "text": content}]
        kinds = [
            ("image", None) if p.get("type") == "image" else ("text", p["text"]) for p in parts
        ]
        if message["role"] == "tool":
            expected.append(("tool", [k for k in kinds if k[0] == "text"]))
            images = [k for k in kinds if k[0] == "image"]
            if images:  # a text tool's result has none, so no user message follows it
                expected.append(("user", images))
        elif message["role"] == "assistant":
            expected.append(("assistant", []))  # a reply that is only a tool call
        else:
            expected.append((message["role"], kinds))
    sent = []
    for message in requests[-1]["messages"]:
        content = message.get("content")
        parts = content if isinstance(content, list) else (
            [{"type": "text", "text": content}] if content else []
        )  # fmt: skip
        kinds = [
            ("image", None) if p["type"] == "image_url" else ("text", p["text"]) for p in parts
        ]
        sent.append((message["role"], kinds))
    assert len(sent) == len(expected)
    for number, (ours, theirs) in enumerate(zip(sent, expected, strict=True)):
        assert ours == theirs, f"message {number} differs"
    # The tool calls and the schema: evaluation's request carries what TRL rendered from.
    made = [m for m in conversation if m["role"] == "assistant" and m.get("tool_calls")]
    assert [
        (c["tool_calls"][0]["function"]["name"], c["tool_calls"][0]["function"]["arguments"])
        for c in made
    ] == calls
    schema = next(iter(Recording.schemas[0].values()))
    assert schema == requests[-1]["tools"]
    # And the pixels: the renders RL showed are the JPEGs evaluation sent.
    rl_images = [
        np.asarray(p["image"])
        for m in conversation
        if m["role"] == "tool" and isinstance(m["content"], list)  # a text tool's is text
        for p in m["content"]
        if p.get("type") == "image"
    ]
    eval_images = [decode_image(step.image.data) for step in episode.renders]
    assert len(rl_images) == 3
    for ours, theirs in zip(eval_images, rl_images, strict=True):
        assert np.array_equal(ours, theirs)
