"""A benchmark is one record: registered once, it is loaded, read with its official rule,
scored and reported with its own columns and aggregation (the recipe of docs/architecture.md)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from think3d.answers import OfficialReader, read_answer
from think3d.bench.benchmarks import BENCHMARK_RECORDS, Benchmark, benchmark_record
from think3d.bench.datasets import load_benchmark
from think3d.bench.evaluate import rescore
from think3d.bench.report import build_table, write_report
from think3d.bench.results import ResultRow
from think3d.bench.samples import Sample
from think3d.errors import InvalidInputError


def _load(root: Path, work: Path, subset: str) -> list[Sample]:
    rows = [json.loads(line) for line in (root / "items.jsonl").read_text().splitlines()]
    return [
        Sample(
            id=row["id"], images=(), question=row["q"], options={"A": "yes", "B": "no"},
            answer=row["a"], category=row["kind"], source={"benchmark": "toy"},
        )
        for row in rows
        if subset == "all" or row["kind"] == "near"
    ]  # fmt: skip


def _extract(text: str, letters) -> str | None:
    """The toy benchmark's official rule: the last character, if it is a letter offered."""
    last = text.strip()[-1:].upper()
    return last if last in letters else None


def _mean_of_kinds(accuracy, scores) -> None:
    accuracy["Mean"] = (accuracy.get("Near", 0.0) + accuracy.get("Far", 0.0)) / 2


TOY = Benchmark(
    name="toy",
    hub_repo="someone/toy",
    hub_files=("items.jsonl",),
    subsets=("near", "all"),
    scoring_subset="all",
    load=_load,
    reader=OfficialReader(_extract),
    columns=("Near", "Far", "Mean"),
    column_of={"near": "Near", "far": "Far"},
    aggregate=_mean_of_kinds,
    derived_counts={"Mean": ("Near", "Far")},
    table_order=9,
)


@pytest.fixture
def toy(tmp_path, monkeypatch):
    from think3d.answers import OFFICIAL_READERS

    # What the registry's own line does for a benchmark module (and register_reader).
    monkeypatch.setitem(BENCHMARK_RECORDS, "toy", TOY)
    monkeypatch.setitem(OFFICIAL_READERS, "toy", TOY.reader)
    folder = tmp_path / "toy"
    folder.mkdir()
    items = [
        {"id": f"q{k}", "q": f"Question {k}?", "a": "AB"[k % 2], "kind": ("near", "far")[k // 3]}
        for k in range(6)
    ]
    (folder / "items.jsonl").write_text("".join(json.dumps(i) + "\n" for i in items))
    return folder


def test_a_registered_benchmark_loads_reads_scores_and_reports(toy, tmp_path):
    assert benchmark_record("toy") is TOY
    assert [s.id for s in load_benchmark("toy", "near", toy)] == ["q0", "q1", "q2"]
    assert len(load_benchmark("toy", "all", toy)) == 6
    with pytest.raises(InvalidInputError, match="use one of near, all"):
        load_benchmark("toy", "tiny", toy)
    assert read_answer("I think it is B", "AB", "toy").method == "official"
    # Answers come from the data set (its scoring subset): q0..q5 are A, B, A, B, A, B.
    predictions = tmp_path / "predictions.jsonl"
    outputs = ["A", "A", "A", "B", "B", "B"]  # near: 2 of 3 right; far: 2 of 3 right
    predictions.write_text(
        "".join(
            json.dumps({"id": f"q{k}", "output": f"So: {o}"}) + "\n" for k, o in enumerate(outputs)
        )
    )
    scored = rescore(predictions, "toy", data_dir=toy)
    assert [r.method for r in scored.rows] == ["official"] * 6
    table = scored.table
    assert table.columns == ["Near", "Far", "Mean"]
    (cells,) = table.rows.values()
    assert cells["Near"][0] == pytest.approx(200 / 3) and cells["Mean"][0] == pytest.approx(200 / 3)
    assert cells["Mean"][2] == 6  # the derived column counts both kinds
    run = tmp_path / "run"
    run.mkdir()
    (run / "results.jsonl").write_text(
        "".join(json.dumps(row.to_json()) + "\n" for row in scored.rows)
    )
    write_report([run], tmp_path / "report")
    assert "## toy" in (tmp_path / "report" / "report.md").read_text()


def test_an_unknown_benchmark_lists_the_registry():
    with pytest.raises(InvalidInputError, match="use one of mindcube, blink, vsibench"):
        benchmark_record("mmsi")
    row = ResultRow(
        id="x", run=0, benchmark="blink", category="Multi-view", answer="B",
        status="answered", correct=True,
    )  # fmt: skip
    assert build_table({"r": [row]}, "blink").columns == ["Multi-view"]
