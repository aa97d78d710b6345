"""Scoring: official extractors, the strict tag first, MRA by hand, real BLINK outputs."""

from __future__ import annotations

import json

import pytest

from think3d.bench.scoring import (
    blink_extract,
    extract_answer,
    mean_relative_accuracy,
    mindcube_extract,
    score_answer,
    vsi_extract,
)

from ..test_cli import think3d


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("The answer is B. Because A. is wrong", "A"),  # official: the LAST "X." wins
        ("B.", "B"),
        ("I choose C", "C"),
        ("nothing", None),
    ],
)
def test_mindcube_official_extractor(text, expected):
    assert mindcube_extract(text, "ABCD") == expected


def test_tag_comes_before_the_official_cascade():
    text = "Option A. seems right at first, but D. is ruled out... <answer>B</answer>"
    assert mindcube_extract(text, "ABCD") == "D"  # the official rule misreads this
    assert extract_answer(text, "mindcube", {"A": "", "B": "", "C": "", "D": ""}) == ("B", "tag")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("(B)", "B"),
        ("A", "A"),
        ("Both (A) and (B) are possible.\n\nI pick (A).", "A"),
        ("It is (A) or (B).", None),
        ("no letter", None),
    ],
)
def test_blink_official_extractor(text, expected):
    assert blink_extract(text, "AB") == expected


@pytest.mark.parametrize(
    ("text", "expected"), [("B. right", "B"), ("c", "C"), ("The answer is B", None), ("", None)]
)
def test_vsi_first_word(text, expected):
    assert vsi_extract(text, "ABCD") == expected


@pytest.mark.parametrize(
    ("text", "answer", "correct", "method"),
    [
        ("<answer>(B)</answer>", "(B)", True, "tag"),
        ("<answer>b</answer>", "B", True, "tag"),
        ("B", "B", True, "official"),
        ("I refuse", "A", False, "none"),
        ("<answer>A</answer><answer>C</answer>", "C", True, "tag_multiple"),
    ],
)
def test_score_answer(text, answer, correct, method):
    scored = score_answer(text, answer, "blink", {"A": "x", "B": "y", "C": "z"})
    assert (scored.correct, scored.method) == (correct, method)


def test_mra_by_hand():
    # |ŷ − y| / y = 0.1 passes every θ with 1 − θ > 0.1, i.e. θ ≤ 0.85: 8 of 10 thresholds.
    assert mean_relative_accuracy(11.0, 10.0) == pytest.approx(0.8)
    assert mean_relative_accuracy(10.0, 10.0) == 1.0
    assert mean_relative_accuracy(16.0, 10.0) == 0.0  # error 0.6 > 0.5
    assert mean_relative_accuracy(7.5, 10.0) == pytest.approx(0.5)  # 0.25: θ 0.50..0.70
    assert mean_relative_accuracy(None, 10.0) == 0.0


@pytest.mark.parametrize("model", ["GPT4o", "GPT4Turbo", "QwenVLMax"])
def test_real_blink_outputs_match_the_official_predictions(shared_copy, model):
    items = json.loads(shared_copy(f"blink/outputs_{model}_Multi-view_Reasoning.json").read_text())[
        "val"
    ]
    options = {"A": "left", "B": "right"}
    mismatches = [
        i["idx"]
        for i in items
        if f"({extract_answer(i['full_prediction'], 'blink', options)[0] or 'Z'})"
        != i["prediction"]
    ]
    # Every official prediction is reproduced, "(Z)" (no answer) included, without the
    # official pipeline's LLM call.
    assert mismatches == []


def test_score_command_rescores_outputs(shared_copy, tmp_path):
    items = json.loads(
        shared_copy("blink/outputs_GPT4Turbo_Multi-view_Reasoning.json").read_text()
    )["val"]
    predictions = tmp_path / "gpt4turbo.jsonl"
    predictions.write_text(
        "".join(
            json.dumps(
                {
                    "id": i["idx"],
                    "output": i["full_prediction"],
                    "answer": i["answer"],
                    "options": {"A": "left", "B": "right"},
                }
            )
            + "\n"
            for i in items
        )
    )
    result = think3d("score", str(predictions), "--benchmark", "blink", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    scored = [
        json.loads(line) for line in (tmp_path / "gpt4turbo.scored.jsonl").read_text().splitlines()
    ]
    accuracy = 100 * sum(r["correct"] for r in scored) / len(scored)
    official = 100 * sum(i["prediction"] == i["answer"] for i in items) / len(items)
    assert accuracy == pytest.approx(official)  # 70 / 133 = 52.63 %
    assert "52.63" in result.stdout
