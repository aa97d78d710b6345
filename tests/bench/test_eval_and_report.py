"""`think3d eval` end to end against the loopback model server: killed halfway, resumed with
identical results; reports and heatmaps rebuilt from the JSONL alone."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from PIL import Image

from think3d.bench.report import build_table, tool_use, write_report
from think3d.bench.results import ResultRow, read_results

from ..chat_server import ChatServer, error, reply


def responder(body):
    """Deterministic per question, whatever the order: one render, then a fixed letter."""
    question = json.dumps(body["messages"][1]["content"])
    group = int(re.search(r"group(\d+)", question).group(1))
    if not any(m["role"] == "tool" for m in body["messages"]):
        return reply(
            "Let me look.",
            [
                {
                    "arguments": {
                        "camera": 1 + group % 2,
                        "mode": "global",
                        "azimuth": 15 * group % 180,
                        "elevation": 30,
                    }
                }
            ],
        )
    return reply(f"<answer>{'ABCD'[group % 4]}</answer>")


def eval_command(server, data, weights, out, limit=8):
    return [
        sys.executable,
        "-m",
        "think3d",
        "eval",
        "--benchmark",
        "mindcube",
        "--model",
        f"openai:scripted@{server.base_url}",
        "--out",
        str(out),
        "--data-dir",
        str(data),
        "--weights",
        str(weights),
        "--device",
        "cpu",
        "--concurrency",
        "2",
        "--limit",
        str(limit),
    ]


def run_command(command: list[str], env: dict) -> subprocess.CompletedProcess[str]:
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)


def kill_after_results(command: list[str], env: dict, out: Path, count: int) -> None:
    """Start ``command``, SIGKILL it once ``out/results.jsonl`` has ``count`` lines."""
    process = subprocess.Popen(
        command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    results = out / "results.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if results.is_file() and len(results.read_text().splitlines()) >= count:
            break
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()


def test_eval_killed_halfway_resumes_with_identical_results(eval_env, tmp_path: Path):
    data, weights, env = eval_env
    with ChatServer(responder=responder, delay=0.15) as server:
        reference = run_command(eval_command(server, data, weights, tmp_path / "ref"), env)
        assert reference.returncode == 0, reference.stderr
        out = tmp_path / "resumed"
        kill_after_results(eval_command(server, data, weights, out), env, out, 3)
        partial = len(read_results(out))
        assert 3 <= partial < 8
        resumed = run_command(eval_command(server, data, weights, out), env)
        assert resumed.returncode == 0, resumed.stderr

    def key(rows):
        return sorted((r.id, r.run, r.prediction, r.correct, r.renders) for r in rows)

    final = read_results(out)
    assert len(final) == 8
    assert key(final) == key(read_results(tmp_path / "ref"))
    # Nothing finished before the kill ran again: each (id, run) has exactly one line.
    lines = [
        json.loads(line)
        for line in (out / "results.jsonl").read_text().splitlines()
        if line.strip().startswith("{") and line.strip().endswith("}")
    ]
    assert len(lines) == 8 and len({(r["id"], r["run"]) for r in lines}) == 8
    row = final[0]
    assert (out / row.trajectory / "trajectory.json").is_file()
    assert row.views and row.reconstruction["backend"] == "pi3"


def synthetic_results(folder: Path, accuracy_by_run: dict[int, dict[str, int]]) -> Path:
    """Ten MindCube answers per setting and run; ``accuracy_by_run[run][setting]`` correct."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for run, per_setting in accuracy_by_run.items():
        for setting, correct in per_setting.items():
            for k in range(10):
                rows.append(
                    {
                        "id": f"{setting}_{k}",
                        "run": run,
                        "benchmark": "mindcube",
                        "category": setting,
                        "answer": "A",
                        "options": {"A": "", "B": "", "C": "", "D": ""},
                        "prediction": "A" if k < correct else "B",
                        "method": "tag",
                        "correct": k < correct,
                        "status": "answered",
                        "views": [
                            {
                                "camera": 1,
                                "mode": "global" if k % 2 else "ego",
                                "azimuth": 30.0 * k - 150,
                                "elevation": 10.0 * k - 40,
                            }
                        ],
                        "renders": 1,
                        "tokens": {"prompt": 1000, "completion": 100},
                        "seconds": {"model": 2.0, "render": 0.01, "total": 2.5},
                    }
                )
    (folder / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return folder


def test_report_tables_are_right_on_known_results(tmp_path: Path):
    a = synthetic_results(
        tmp_path / "A",
        {0: {"among": 5, "around": 6, "rotation": 7}, 1: {"among": 7, "around": 6, "rotation": 9}},
    )
    b = synthetic_results(tmp_path / "B", {0: {"among": 8, "around": 8, "rotation": 8}})
    runs = {"A": read_results(a), "B": read_results(b)}
    table = build_table(runs, "mindcube")
    assert table.columns == ["Among", "Rotation", "Around", "Overall"]
    mean, std, n = table.rows["A"]["Among"]
    assert (mean, n) == (60.0, 10) and std == pytest.approx(14.1421, abs=1e-3)
    assert table.rows["A"]["Overall"][0] == pytest.approx(((18 / 30) + (22 / 30)) / 2 * 100)
    assert table.rows["B"]["Rotation"] == (80.0, 0.0, 10)
    markdown = table.markdown(baseline="A")
    assert "80.0 ± 0.0 (n=10) (+0.0)" in markdown  # B's rotation vs A's mean of 70 and 90
    assert "| chance | 25.0 | 25.0 | 25.0 | 25.0 |" in markdown
    use = tool_use(runs["A"])
    assert use["renders_per_episode"] == 1.0 and use["global_share"] == 0.5
    assert use["tokens_per_sample"] == 1100


def test_report_command_writes_tables_csv_and_heatmaps(tmp_path: Path):
    from ..test_cli import think3d

    a = synthetic_results(tmp_path / "A", {0: {"among": 5, "around": 6, "rotation": 7}})
    b = synthetic_results(tmp_path / "B", {0: {"among": 9, "around": 9, "rotation": 9}})
    result = think3d(
        "report",
        str(a),
        str(b),
        "--baseline",
        str(a),
        "--out",
        str(tmp_path / "report"),
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    report = (tmp_path / "report" / "report.md").read_text()
    assert "| B | 90.0 ± 0.0 (n=10) (+40.0)" in report
    assert (tmp_path / "report" / "mindcube.csv").read_text().startswith("run,column,mean")
    heatmaps = sorted((tmp_path / "report").glob("heatmap_*.png"))
    assert len(heatmaps) == 6  # 2 runs x 3 settings
    with Image.open(heatmaps[0]) as image:
        assert image.size[0] > 400 and image.mode in ("RGBA", "RGB")
    summary = write_report([a], tmp_path / "again")
    assert summary["tables"]["mindcube"]["A"]["Among"][0] == 50.0


def test_vsi_table_has_the_paper_columns_and_blink_beside(tmp_path: Path):
    rows = []
    for category, correct in (
        ("Route Plan", 4),
        ("Rel. Dir. (easy)", 8),
        ("Rel. Dir. (medium)", 6),
        ("Rel. Dir. (hard)", 4),
        ("Rel. Dist.", 5),
        ("App. Order", 7),
    ):
        rows += [
            {
                "id": f"{category}{k}",
                "run": 0,
                "benchmark": "vsibench",
                "category": category,
                "correct": k < correct,
                "options": {"A": "", "B": ""},
            }
            for k in range(10)
        ]
    rows += [
        {
            "id": f"b{k}",
            "run": 0,
            "benchmark": "blink",
            "category": "Multi-view",
            "correct": k < 3,
            "options": {"A": "", "B": ""},
            "answer": "B" if k else "A",
        }
        for k in range(4)
    ]
    table = build_table({"run": [ResultRow.from_json(r) for r in rows]}, "vsibench")
    assert table.columns == [
        "Route Plan",
        "Rel. Dir.",
        "Rel. Dist.",
        "App. Order",
        "Avg",
        "BLINK MV",
    ]
    cells = table.rows["run"]
    assert cells["Rel. Dir."][0] == pytest.approx(60.0)  # mean of 80, 60, 40
    assert cells["Rel. Dir."][2] == 30
    assert cells["Avg"][0] == pytest.approx((40 + 60 + 50 + 70) / 4)
    assert cells["BLINK MV"][0] == 75.0
    # Always (B) on these four items (3 of 4 are B), not the val split's 55.64 %.
    assert table.chance["BLINK MV"] == pytest.approx(75.0)


def test_vsi_chance_row_fills_rel_dir_and_avg_like_the_accuracy():
    rows = []
    # Rel. Dir. easy/medium/hard with 2, 3 and 4 options; the other tasks with 4.
    for category, letters in (
        ("Route Plan", "ABCD"),
        ("Rel. Dir. (easy)", "AB"),
        ("Rel. Dir. (medium)", "ABC"),
        ("Rel. Dir. (hard)", "ABCD"),
        ("Rel. Dist.", "ABCD"),
        ("App. Order", "ABCD"),
    ):
        rows += [
            {
                "id": f"{category}{k}",
                "run": 0,
                "benchmark": "vsibench",
                "category": category,
                "correct": False,
                "options": dict.fromkeys(letters, ""),
            }
            for k in range(4)
        ]
    table = build_table({"run": [ResultRow.from_json(r) for r in rows]}, "vsibench")
    rel_dir = (50 + 100 / 3 + 25) / 3  # 36.1: the mean of the levels, as for accuracy
    assert table.chance["Rel. Dir."] == pytest.approx(rel_dir)
    assert table.chance["Avg"] == pytest.approx((25 + rel_dir + 25 + 25) / 4)
    assert "| chance | 25.0 | 36.1 | 25.0 | 25.0 | 27.8 |" in table.markdown()


def test_empty_cells_print_a_dash_and_seconds_share_one_population(tmp_path: Path):
    rows = read_results(
        synthetic_results(tmp_path / "A", {0: {"among": 5, "around": 6, "rotation": 7}})
    )
    rows = [r for r in rows if r.category != "rotation"]
    seconds = {**rows[0].seconds, "reconstruction": 20.0}  # 1 of 20 reconstructs
    rows[0] = dataclasses.replace(rows[0], seconds=seconds)
    table = build_table({"A": rows}, "mindcube")
    assert "nan" not in table.markdown() and "| – |" in table.markdown()
    use = tool_use(rows)
    assert use["seconds_per_sample"]["reconstruction"] == pytest.approx(20.0 / 20)
    assert use["methods"] == {"tag": 20}


def test_eval_without_a_subset_flag_evaluates_mindcube_1k(tmp_path: Path):
    from .fixtures import mindcube_1k_folder

    data = mindcube_1k_folder(tmp_path / "mc")
    env = {**os.environ, "THINK3D_CACHE_DIR": str(tmp_path / "cache")}
    with ChatServer(responder=lambda body: reply("<answer>A</answer>")) as server:
        done = subprocess.run(
            [sys.executable, "-m", "think3d", "eval", "--benchmark", "mindcube",
             "--model", f"openai:scripted@{server.base_url}", "--policy", "no-tools",
             "--out", str(tmp_path / "run"), "--data-dir", str(data), "--concurrency", "8"],
            env=env, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
    assert done.returncode == 0, done.stderr
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["subset"] == "tiny" and len(config["samples"]) == 1050
    assert len(read_results(tmp_path / "run")) == 1050


def test_a_rerun_that_fails_the_same_way_says_what_to_change(tmp_path: Path):
    from .fixtures import mindcube_folder

    data = mindcube_folder(tmp_path / "mc", per_setting=2)
    env = {**os.environ, "THINK3D_CACHE_DIR": str(tmp_path / "cache")}
    refusal = "At most 1 image(s) may be provided in one prompt."

    def run():
        with ChatServer(responder=lambda body: error(400, message=refusal)) as server:
            return subprocess.run(
                [sys.executable, "-m", "think3d", "eval", "--benchmark", "mindcube",
                 "--limit", "2", "--policy", "no-tools",
                 "--model", f"openai:scripted@{server.base_url}", "--out", str(tmp_path / "run"),
                 "--data-dir", str(data)],
                env=env, capture_output=True, text=True, timeout=300,
            )  # fmt: skip

    first = run()
    assert first.returncode != 0 and "rerun the same command to retry them" in first.stderr
    rows = read_results(tmp_path / "run")
    assert rows and all(refusal in (r.error or "") for r in rows)  # the server's own words
    second = run()
    assert second.returncode != 0
    assert "failed again with the same error" in second.stderr
    assert "a rerun as it is will fail the same way" in second.stderr
    assert "--max-images" in second.stderr
