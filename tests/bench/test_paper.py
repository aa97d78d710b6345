"""The paper's rows: which run stands for which row, with what protocol, and the documented
commands that reproduce them."""

from __future__ import annotations

import json
import re
import shlex
from collections import Counter
from pathlib import Path

import pytest

from think3d.bench.paper import (
    MINDCUBE_COMPOSITION_NOTE,
    PAPER_MODELS,
    PAPER_PROTOCOL,
    PAPER_ROWS,
    compare,
    paper_model_key,
)
from think3d.bench.report import build_table, write_report
from think3d.bench.results import read_results

from .fixtures import blink_folder, mindcube_1k_folder, vsibench_folder
from .test_eval_and_report import synthetic_results

DOCS = Path(__file__).parents[2] / "docs" / "reproducing.md"
PROTOCOL = {
    "runs": 3,
    "temperature": 1.0,
    "max_tokens": 1024,
    "views": "paper",
    "backend": "pi3",
}


def test_k_follows_the_base_model_not_the_names_first_letters():
    # "up to two exploration iterations for proprietary models and up to three for
    # Qwen3-VL-4B": T3RL and GRPO are trained Qwen3-VL-4B models.
    for row in PAPER_ROWS:
        if row.policy != "think3d" or row.table == "Table 3":
            continue
        expected = (
            2 if row.model in ("gpt-4.1", "gemini-2.5-pro") and row.benchmark != "mindcube" else 3
        )
        assert row.max_renders == expected, (row.label, row.benchmark)
    t3rl = [r for r in PAPER_ROWS if r.model == "qwen3-vl-4b-t3rl" and r.policy == "think3d"]
    assert {r.benchmark: r.max_renders for r in t3rl} == {"mindcube": 3, "vsibench": 3, "blink": 3}


@pytest.mark.parametrize(
    ("model", "key"),
    [
        ("gpt-4.1@http://localhost:8000/v1/", "gpt-4.1"),
        ("gpt-4.1-2025-04-14@https://api.openai.com/v1/", "gpt-4.1"),
        ("gpt-4.1-mini@https://api.openai.com/v1/", None),
        (
            "gemini-2.5-pro@https://generativelanguage.googleapis.com/v1beta/openai/",
            "gemini-2.5-pro",
        ),
        ("Qwen/Qwen3-VL-4B-Instruct@http://localhost:8000/v1/", "qwen3-vl-4b-instruct"),
        ("hf:Qwen/Qwen3-VL-4B-Instruct", "qwen3-vl-4b-instruct"),
        ("Qwen/Qwen3-VL-4B-Thinking@http://localhost:8000/v1/", None),
        ("someone/Qwen3-VL-4B-Instruct-T3RL@http://localhost:8000/v1/", None),
        ("runs/rl/think3d@http://localhost:8000/v1/", None),
        ("hongxingli/SpatialLadder-3B@http://localhost:8000/v1/", "spatialladder-3b"),
    ],
)
def test_models_match_the_papers_exactly(model, key):
    assert paper_model_key({"model": model}) == key


def test_a_trained_checkpoint_declares_its_row():
    settings = {
        "model": "runs/rl/think3d@http://localhost:8000/v1/",
        "paper_row": "qwen3-vl-4b-t3rl",
    }
    assert paper_model_key(settings) == "qwen3-vl-4b-t3rl"
    run = {**settings, **PROTOCOL, "benchmark": "vsibench", "subset": "tiny", "policy": "think3d",
           "ablation": None, "max_renders": 3}  # fmt: skip
    (found,) = compare(run, "vsibench")
    assert found.row.label == "Think3D (Qwen3-VL-4B T3RL)" and found.comparable
    from think3d.bench.evaluate import EvalSettings
    from think3d.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="qwen3-vl-4b-t3rl"):
        EvalSettings("vsibench", agent=None, paper_row="t3rl")  # type: ignore[arg-type]


def _run(tmp_path: Path, name: str, **settings) -> Path:
    folder = synthetic_results(tmp_path / name, {0: {"among": 5, "around": 6, "rotation": 7}})
    config = {"benchmark": "mindcube", "subset": "tiny", "policy": "think3d", "ablation": None,
              "model": "gpt-4.1@https://api.openai.com/v1/", "max_renders": 3, **PROTOCOL,
              **settings}  # fmt: skip
    (folder / "config.json").write_text(json.dumps(config))
    return folder


def test_the_report_prints_paper_numbers_only_beneath_runs_with_the_papers_protocol(tmp_path):
    paper = _run(tmp_path, "paper")
    cheap = _run(tmp_path, "cheap", runs=1, temperature=0.0, views="ours")
    write_report([paper, cheap], tmp_path / "report")
    report = (tmp_path / "report" / "report.md").read_text()
    assert (
        report.count("| ↳ paper: Table 1, Think3D (GPT-4.1) | 51.17 | 63.00 | 57.50 | 55.25 |") == 1
    )
    assert (
        "| ↳ paper: Table 1, Think3D (GPT-4.1): not comparable (paper: runs 3, T = 1, views "
        "paper; this run: runs 1, T = 0, views ours) |"
    ) in report
    # The numbers appear once (beneath the paper-protocol run); the note beneath them.
    assert report.count("51.17") == 1
    assert report.count(MINDCUBE_COMPOSITION_NOTE) == 1
    lines = report.splitlines()
    numbers = next(i for i, line in enumerate(lines) if "51.17" in line)
    assert MINDCUBE_COMPOSITION_NOTE in lines[numbers + 1]


@pytest.mark.parametrize(
    ("change", "difference"),
    [
        ({"max_renders": 2}, "K = 3; this run: K = 2"),
        ({"backend": "da3"}, "backend pi3; this run: backend da3"),
        ({"max_tokens": 2048}, "tokens/turn 1024; this run: tokens/turn 2048"),
        ({"subset": "sample-40"}, "subset tiny; this run: subset sample-40"),
        ({"runs": 1}, "runs 3; this run: runs 1"),
        ({"tools": "spatial"}, "tools think3d; this run: tools spatial"),
    ],
)
def test_every_protocol_setting_is_compared(tmp_path, change, difference):
    config = json.loads((_run(tmp_path, "run", **change) / "config.json").read_text())
    (found,) = compare(config, "mindcube")
    assert not found.comparable and difference in found.describe()
    table = build_table({"run": read_results(tmp_path / "run")}, "mindcube", {"run": config})
    assert table.paper == {} and difference in table.markdown()


def test_blinks_tiny_subset_is_its_val_split():
    config = {"benchmark": "blink", "subset": "tiny", "model": "gpt-4.1", "policy": "no-tools",
              "ablation": None, **PROTOCOL}  # fmt: skip
    (found,) = compare(config, "blink")
    assert found.comparable


def test_a_config_without_protocol_settings_is_not_comparable(tmp_path):
    # Older run folders record neither backend nor tokens: never assumed to be the paper's.
    config = {"benchmark": "blink", "subset": "val", "model": "gpt-4.1", "policy": "no-tools",
              "ablation": None, "max_renders": 3, "runs": 3, "temperature": 1.0}  # fmt: skip
    (found,) = compare(config, "blink")
    assert found.describe() == "paper: tokens/turn 1024; this run: tokens/turn none"


def test_table_1_holds_the_other_rows_as_data():
    others = {"SpatialLadder-3B", "Spatial-MLLM-4B", "VST-7B-SFT", "Tiger", "PySpatial", "GCA"}
    rows = [r for r in PAPER_ROWS if r.label in others]
    assert len(rows) == 6 and sum(len(r.values) for r in rows) == 24
    assert rows[0].values == {"Among": 43.2, "Rotation": 35.0, "Around": 50.8, "Overall": 43.5}
    reproducible = {r.label for r in rows if r.reproducible}
    assert reproducible == {"SpatialLadder-3B", "VST-7B-SFT"}  # served by vLLM, no tools
    assert all(r.policy == "other" for r in rows if r.label in ("Tiger", "PySpatial", "GCA"))
    assert "VGGT" in PAPER_MODELS["spatial-mllm-4b"].note
    docs = DOCS.read_text()
    for label in others:
        assert f"| {label} |" in docs


def test_mindcube_1k_is_counted_by_setting_and_the_papers_cells_fit_400_around(tmp_path):
    from think3d.bench.datasets import load_benchmark

    samples = load_benchmark("mindcube", "tiny", mindcube_1k_folder(tmp_path / "mc"))
    assert Counter(s.category for s in samples) == {"among": 600, "around": 250, "rotation": 200}
    # The note's claims, checked on the paper's nine rows of general-purpose models.
    models = {"gpt-4.1", "gemini-2.5-pro", "qwen3-vl-4b-instruct", "qwen3-vl-4b-t3rl",
              "qwen3-vl-4b-grpo"}  # fmt: skip
    general = [r for r in PAPER_ROWS if r.table == "Table 1" and r.model in models]
    assert len(general) == 9

    def fits(percent: float, count: int) -> bool:
        # A whole number of items, within the rounding of a two-decimal percentage.
        items = percent * count / 100
        return abs(items - round(items)) <= count * 0.00005 + 1e-9

    assert all(fits(r.values["Among"], 600) and fits(r.values["Rotation"], 200) for r in general)
    assert sum(fits(r.values["Around"], 250) for r in general) == 1
    assert sum(fits(r.values["Around"], 400) for r in general) == 7
    weighted = [
        (600 * r.values["Among"] + 200 * r.values["Rotation"] + 400 * r.values["Around"]) / 1200
        for r in general
    ]
    assert (
        sum(abs(w - r.values["Overall"]) < 0.006 for w, r in zip(weighted, general, strict=True))
        == 6
    )


def _documented_commands() -> list[str]:
    text = DOCS.read_text()
    return [line for line in re.findall(r"^think3d eval .*$", text, re.M) if "--out runs/t" in line]


def test_the_documented_commands_are_the_papers_rows_commands():
    documented = _documented_commands()
    expected = [row for row in PAPER_ROWS if row.reproducible]
    assert len(documented) == len(expected)
    for row in expected:
        assert any(row.command(line.rsplit("--out ", 1)[1]) == line for line in documented), row
    for line in documented:
        for flag in ("--runs 3", "--temperature 1.0", "--max-tokens 1024", "--subset"):
            assert flag in line, line
    assert "--max-renders 2" not in " ".join(line for line in documented if "t3rl" in line)
    assert "reports single runs" not in DOCS.read_text()


def test_each_documented_command_records_a_run_its_paper_row_matches(
    tmp_path, monkeypatch, shared_copy, eval_env
):
    """Every command of docs/reproducing.md, run for 0 samples: its config.json is matched,
    with the paper's protocol, to the row it reproduces (the BLINK subset, the URL in the model
    id and the declared rows of trained checkpoints included)."""
    from typer.testing import CliRunner

    from think3d.cli import app

    mindcube, weights, env = eval_env
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test")
    monkeypatch.setenv("GEMINI_API_KEY", "test")
    data = {
        "mindcube": mindcube,
        "blink": blink_folder(tmp_path / "blink"),
        "vsibench": vsibench_folder(
            tmp_path / "vsi", shared_copy("video/house.mp4"), per_task=50, scenes=2
        ),
    }
    runner = CliRunner()
    by_label = {(r.label, r.benchmark, r.table): r for r in PAPER_ROWS}
    for number, line in enumerate(_documented_commands()):
        arguments = shlex.split(line)[1:]
        out = tmp_path / f"run{number}"
        arguments[arguments.index("--out") + 1] = str(out)
        benchmark = arguments[arguments.index("--benchmark") + 1]
        arguments += ["--limit", "0", "--data-dir", str(data[benchmark])]
        if "--backend" in arguments:
            arguments += ["--weights", str(weights)]
        done = runner.invoke(app, arguments)
        assert done.exit_code == 0, (line, done.output)
        config = json.loads((out / "config.json").read_text())
        assert "@" not in str(config["model"]) or config["model"].split("@")[1].startswith("http")
        found = compare(config, benchmark)
        assert found and all(c.comparable for c in found), (line, [c.describe() for c in found])
        assert any(
            by_label.get((c.row.label, c.row.benchmark, c.row.table)) is c.row for c in found
        )
        assert config["runs"] == PAPER_PROTOCOL.runs and config["max_tokens"] == 1024
