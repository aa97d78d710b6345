"""Answer parsing on real model outputs (shared/data/blink) and constructed hard cases.

On the 3 x 133 real BLINK Multi-view answers, our parser agrees with the official matcher's
`prediction` on 396 of 399. The three differences (QwenVLMax items 38, 88 and 128) are replies
that never commit to an option: the official matcher returns "(Z)" (no answer) and we return
None; both count as wrong. Unlike the official matcher we need no LLM call: the official
pipeline asked an LLM for GPT-4o's 24 replies that only say "moving to the right"; we read
the option text of the leading sentence and agree with it on all 24.
"""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from think3d.answers import ParsedChoice, answer_blocks, parse_choice

BLINK_OPTIONS = {"A": "left", "B": "right"}  # the Multi-view Reasoning options


@pytest.mark.parametrize("model", ["GPT4o", "GPT4Turbo", "QwenVLMax"])
def test_agreement_with_the_official_matcher_on_real_outputs(shared_copy, model):
    path = shared_copy(f"blink/outputs_{model}_Multi-view_Reasoning.json")
    items = json.loads(path.read_text())["val"]
    assert len(items) == 133
    disagreements = []
    for item in items:
        parsed = parse_choice(item["full_prediction"], BLINK_OPTIONS)
        ours = f"({parsed.choice})" if parsed.choice else None
        if ours != item["prediction"]:
            disagreements.append((item["idx"], ours, item["prediction"]))
    expected = {
        "GPT4o": [],
        "GPT4Turbo": [],
        "QwenVLMax": [
            ("val_Multi-view_Reasoning_38", None, "(Z)"),
            ("val_Multi-view_Reasoning_88", None, "(Z)"),
            ("val_Multi-view_Reasoning_128", None, "(Z)"),
        ],
    }
    assert disagreements == expected[model]


@pytest.mark.parametrize(
    ("text", "choice", "method"),
    [
        ("<answer>B</answer>", "B", "tag"),
        ("<ANSWER> (c) </ANSWER>", "C", "tag"),
        ("Reasoning about A and D... <answer>B. right</answer>", "B", "tag"),
        ("<answer>right</answer>", "B", "tag"),  # the option's own text
        ("<answer>A</answer> wait, no: <answer>D</answer>", "D", "tag_multiple"),
        ("(B)", "B", "bare"),
        ("b.", "B", "bare"),
        ("Option A looks wrong because... so the answer is (D).", "D", "phrase"),
        ("A is tempting. However, the correct option is:\n\n(C) above", "C", "phrase"),
        ("Final Answer: **B**", "B", "phrase"),
        ("I pick (A) since it matches.", "A", "option_token"),
        ("It moves to the right.", "B", "option_text"),
        ("I considered left and right but cannot tell.", None, "none"),
        ("", None, "none"),
        (None, None, "none"),
        ("<answer></answer>", None, "none"),
    ],
)
def test_hard_cases(text, choice, method):
    options = {"A": "left", "B": "right", "C": "above", "D": "behind"}
    parsed = parse_choice(text, options)
    assert (parsed.choice, parsed.method) == (choice, method)
    assert parsed.strict == (method == "tag")


def test_letters_outside_the_options_are_ignored():
    assert parse_choice("<answer>E</answer>", ["A", "B"]).choice is None
    assert parse_choice("The answer is E.", ["A", "B"]).method == "none"


def test_answer_blocks():
    assert answer_blocks("x <answer> 3.5 m </answer> y <Answer>B</Answer>") == ["3.5 m", "B"]


@pytest.mark.parametrize(
    ("text", "choice"),
    [
        ("**B**", "B"),
        ("Another option is a rotation of the camera.", None),
        ("The answer is **(C)**.", "C"),
        ("Answer: (B) right", "B"),
        ("B) right", "B"),
    ],
)
def test_more_real_world_forms(text, choice):
    options = {"A": "left", "B": "right", "C": "above", "D": "behind"}
    assert parse_choice(text, options).choice == choice


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    pieces=st.lists(
        st.sampled_from(["<answer>", "</answer>", "<ANSWER>", "</Answer>", " A ", "x", "\n", "<"]),
        max_size=12,
    ),
    ignore_case=st.booleans(),
)
def test_tag_bodies_reads_what_the_innermost_regex_reads(pieces, ignore_case):
    # A block is a closing tag and the nearest opening before it: the lazy regex whose body
    # holds no opening tag (on well-formed text, the plain lazy regex).
    import re

    from think3d._tags import tag_bodies

    text = "".join(pieces)
    flags = re.DOTALL | (re.IGNORECASE if ignore_case else 0)
    expected = re.findall(r"<answer>\s*((?:(?!<answer>).)*?)\s*</answer>", text, flags)
    assert tag_bodies(text, "answer", ignore_case=ignore_case) == expected


def test_many_unclosed_tags_are_read_in_linear_time():
    # 90,000 unclosed tags: the lazy regex took minutes here; the reader finds no block.
    from think3d.agent.protocols import read_tool_calls
    from think3d.models.base import ModelReply

    assert read_tool_calls(ModelReply(text="<tool_call>" * 90_000), "text", 0) == ()
    assert parse_choice("<answer>" * 90_000, ["A", "B"]).choice is None


def test_unclosed_tags_do_not_swallow_the_block_after_them():
    from think3d.agent.protocols import read_tool_calls
    from think3d.models.base import ModelReply

    call = '<tool_call>{"name": "render_view", "arguments": {"camera": 2}}</tool_call>'
    calls = read_tool_calls(ModelReply(text="<tool_call>" * 20_000 + call), "text", 0)
    assert [c.name for c in calls] == ["render_view"]
    assert parse_choice("<answer>" * 50_000 + "B</answer>", ["A", "B"]).choice == "B"


@pytest.mark.parametrize(
    "reply",
    [
        "<answer>Ｂ</answer>",
        "<answer>\u200bB\u200b</answer>",
        "<answer>\ufeff(B)</answer>",
        "<answer>right</answer>",
    ],
)
def test_what_reads_as_b_is_b(reply):
    assert parse_choice(reply, {"A": "left", "B": "right"}) == ParsedChoice("B", "tag")
