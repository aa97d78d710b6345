"""The local transformers backend: a tiny random Qwen3-VL through a whole episode.

Generation is constrained by a scripted logits processor, so the real chat template, image
processor, placeholder expansion, vision tower, decoding and tool-call parsing all run.
"""

from __future__ import annotations

import pytest

pytest.importorskip("transformers")

import torch

from think3d.agent import Think3DAgent
from think3d.models.local import TransformersChatModel

from .tiny_qwen import build


class ScriptedDecoding:
    """Forces each generate() call to emit the next scripted reply, then end of turn."""

    def __init__(self, tokenizer, replies: list[str]) -> None:
        self.scripts = [tokenizer.encode(text, add_special_tokens=False) for text in replies]
        self.eos = tokenizer.convert_tokens_to_ids("<|im_end|>")
        self.turn = -1
        self.start = None
        self.last = None
        self.prompt_lengths: list[int] = []

    def __call__(self, input_ids: torch.Tensor, scores: torch.Tensor) -> torch.Tensor:
        length = input_ids.shape[1]
        if self.last is None or length != self.last + 1:  # a new generate() call
            self.turn += 1
            self.start = length
            self.prompt_lengths.append(length)
        self.last = length
        script = self.scripts[self.turn]
        position = length - self.start
        token = script[position] if position < len(script) else self.eos
        forced = torch.full_like(scores, float("-inf"))
        forced[:, token] = 0.0
        return forced


@pytest.fixture(scope="module")
def tiny_qwen(tmp_path_factory):
    return build(tmp_path_factory.mktemp("qwen") / "tiny-qwen3-vl")


def test_whole_episode_with_a_local_qwen3_vl(tiny_qwen, task, scene_source):
    call = (
        '<tool_call>\n{"name": "render_view", "arguments": {"camera": 2, "mode": "global", '
        '"azimuth": 45, "elevation": 30}}\n</tool_call>'
    )
    replies = ["I will look from the right. " + call, "It is on the right. <answer>B</answer>"]
    model = TransformersChatModel(str(tiny_qwen), device="cpu", max_new_tokens=200)
    decoding = ScriptedDecoding(model.tokenizer, replies)
    model.logits_processor = [decoding]
    episode = Think3DAgent(model, protocol="text").run(task, scene_source)
    assert episode.status == "answered" and episode.answer.choice == "B"
    assert len(episode.renders) == 1
    assert episode.renders[0].args.camera == 2 and episode.renders[0].args.azimuth == 45
    first, final = (s for s in episode.steps if type(s).__name__ == "ModelStep")
    assert "<tool_call>" in first.reply.text  # decoded, not stripped as a special token
    assert final.reply.text.endswith("<answer>B</answer>")
    # The second prompt is longer by the first reply plus the render's image tokens.
    assert decoding.prompt_lengths[1] > decoding.prompt_lengths[0] + len(decoding.scripts[0])
    assert first.reply.usage.prompt_tokens == decoding.prompt_lengths[0]
    assert episode.model_id == f"hf:{tiny_qwen}"


def test_prompt_has_one_expanded_slot_per_image(tiny_qwen):
    import numpy as np

    from think3d.images import encode_image
    from think3d.models.base import ImagePart, Message, TextPart

    model = TransformersChatModel(str(tiny_qwen), device="cpu", max_new_tokens=2)
    image = ImagePart(encode_image(np.full((64, 96, 3), 200, np.uint8)))
    text = model.tokenizer.apply_chat_template(
        [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": "hi"}]}],
        tokenize=False,
        add_generation_prompt=True,
    )
    grids = model.image_processor(
        images=[__import__("PIL").Image.new("RGB", (96, 64))], return_tensors="pt"
    )["image_grid_thw"]
    expanded = model._expand_image_pads(text, grids)
    assert expanded.count("<|image_pad|>") == int(grids[0].prod()) // 4
    reply = model.generate([Message(role="user", content=(image, TextPart("hi")))], None)
    assert reply.usage.completion_tokens <= 2


def test_native_tools_are_refused_with_the_fix(tiny_qwen):
    from think3d.errors import InvalidInputError
    from think3d.models.base import Message

    model = TransformersChatModel(str(tiny_qwen), device="cpu", max_new_tokens=2)
    with pytest.raises(InvalidInputError, match="--protocol text"):
        model.generate([Message.text("user", "hi")], [{"type": "function"}])
