"""``think3d score --from lmms-eval|vlmevalkit``: a harness's own output file, scored with the
official extractors, agrees with the harness's own accuracy on replies it reads."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from think3d.bench.evaluate import rescore
from think3d.bench.harness_files import read_predictions
from think3d.errors import InvalidInputError

from ..serve.harness_extractors import lmms_blink, vlmevalkit_exact
from ..test_cli import think3d

REPLIES = ["B", "(A)", "B", "A", "B. right", "The camera moved right. <answer>B</answer>"]
ANSWERS = ["(B)", "(A)", "(A)", "(A)", "(B)", "(B)"]


def lmms_blink_samples(path: Path) -> Path:
    """A samples_think3d_blink_multi_view.jsonl as lmms-eval 0.7.3 --log_samples writes it
    (the fields of a real one, images left out)."""
    lines = []
    for k, (said, answer) in enumerate(zip(REPLIES, ANSWERS, strict=True)):
        parsed = lmms_blink(said)
        lines.append({
            "doc_id": k, "target": answer, "filtered_resps": said,
            "token_counts": [{"input_tokens": 100, "output_tokens": 20}], "doc_hash": "0" * 64,
            "blink_acc": {"id": f"val_Multi-view_Reasoning_{k + 1}",
                          "gt_content": answer.strip("()"), "pred_parsed": parsed, "pred": said,
                          "sub_task": "Multi-view_Reasoning",
                          "is_correct": parsed == answer.strip("()")},
            "input": "Note: You only need to respond with A, B without providing any additional "
                     "information.\nIs the camera moving left or right?\n(A) left\n(B) right",
        })  # fmt: skip
    path.write_text("".join(json.dumps(line) + "\n" for line in lines))
    return path


def test_an_lmms_eval_samples_file_scores_as_lmms_eval_did(tmp_path: Path):
    path = lmms_blink_samples(tmp_path / "samples_blink_multi_view_reasoning.jsonl")
    lines = read_predictions(path, "lmms-eval")
    assert lines[0] == {"id": "val_Multi-view_Reasoning_1", "output": "B", "answer": "B",
                        "options": {"A": "left", "B": "right"}}  # fmt: skip
    scored = rescore(path, "blink", source="lmms-eval")
    theirs = [json.loads(line)["blink_acc"]["is_correct"] for line in path.read_text().splitlines()]
    # lmms-eval reads a leading letter only: the tagged reply (5) is its miss, our hit.
    ours = [row.correct for row in scored.rows]
    assert ours[:5] == theirs[:5] and (ours[5], theirs[5]) == (True, False)
    result = think3d("score", str(path), "--benchmark", "blink", "--from", "lmms-eval",
                     cwd=tmp_path)  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "| 83.33 ± 0.00 (n=6) |" in result.stdout  # 5 of 6
    # The chance line is always (B) on these six items (3 of 6), not the val split's 55.64 %.
    assert "| chance | 50.00 |" in result.stdout and "55.64" not in result.stdout


def test_a_vlmevalkit_prediction_table_scores_as_its_exact_matching_did(tmp_path: Path):
    path = tmp_path / "think3d_BLINK_MV.tsv"
    choices = {"A": "left", "B": "right"}
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, delimiter="\t")
        writer.writerow(["index", "question", "A", "B", "answer", "prediction", "category"])
        for k, (said, answer) in enumerate(zip(REPLIES, ANSWERS, strict=True)):
            writer.writerow([k, "Is the camera moving left or right?", "left", "right",
                             answer.strip("()"), said, "Multi-view_Reasoning"])  # fmt: skip
    scored = rescore(path, "blink", source="vlmevalkit")
    theirs = [
        vlmevalkit_exact(said, choices) == answer.strip("()")
        for said, answer in zip(REPLIES, ANSWERS, strict=True)
    ]
    assert [row.correct for row in scored.rows][:5] == theirs[:5]
    assert {row.category for row in scored.rows} == {"Multi-view"}  # the report's column
    assert scored.rows[0].options == choices


def test_harness_files_that_are_not_what_they_claim_say_so(tmp_path: Path):
    ours = tmp_path / "ours.jsonl"
    ours.write_text(json.dumps({"id": "x", "output": "B", "answer": "B"}) + "\n")
    with pytest.raises(InvalidInputError, match="not an lmms-eval samples file"):
        read_predictions(ours, "lmms-eval")
    older = tmp_path / "older.jsonl"  # an older lmms-eval: the data set's row as "doc"
    doc = {"idx": "val_Multi-view_Reasoning_9", "answer": "(A)", "choices": ["left", "right"]}
    older.write_text(json.dumps({"doc_id": 8, "doc": doc, "resps": [["A"]]}) + "\n")
    assert read_predictions(older, "lmms-eval") == [
        {"id": "val_Multi-view_Reasoning_9", "output": "A", "answer": "(A)",
         "options": ["left", "right"]}
    ]  # fmt: skip
    table = tmp_path / "t.tsv"
    table.write_text("id\tanswer\nx\tB\n")
    with pytest.raises(InvalidInputError, match="not a VLMEvalKit prediction table"):
        read_predictions(table, "vlmevalkit")
    with pytest.raises(InvalidInputError, match=r"\.tsv, \.csv or \.xlsx"):
        read_predictions(tmp_path / "t.json", "vlmevalkit")


def test_always_b_on_the_whole_val_split_is_the_known_55_64(shared_copy):
    from think3d.bench.report import build_table
    from think3d.bench.results import ResultRow
    from think3d.bench.scoring import BLINK_CHANCE_ALWAYS_B

    answers = json.loads(shared_copy("blink/val_answers.json").read_text())
    rows = [
        ResultRow(id=key, run=0, benchmark="blink", category="Multi-view",
                  answer=value.strip("()"), status="answered", correct=False)
        for key, value in answers.items()
        if key.startswith("val_Multi-view_Reasoning_")
    ]  # fmt: skip
    assert len(rows) == 133
    chance = build_table({"run": rows}, "blink").chance["Multi-view"]
    assert chance == pytest.approx(100 * BLINK_CHANCE_ALWAYS_B) == pytest.approx(55.639, abs=1e-3)
