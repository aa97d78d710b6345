"""Hostile files through the CLI entry points: every run exits 0 or 2 with at most one line on
stderr, never a traceback (property-based, in-process for speed; ``THINK3D_FUZZ_EXAMPLES``
raises the example budget)."""

from __future__ import annotations

import contextlib
import io
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from think3d.cli import main
from think3d.synthetic import demo_room

from .strategies import JSON_VALUES, fuzz

FUZZ = fuzz()


def run_cli(*args: str) -> tuple[int, str, str]:
    """``think3d ARGS`` in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    argv = sys.argv
    sys.argv = ["think3d", *args]
    code = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            main()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        sys.argv = argv
    return code, out.getvalue(), err.getvalue()


def assert_clean(code: int, stderr: str, allowed=(0, 2)) -> None:
    assert code in allowed, stderr
    assert "Traceback" not in stderr
    assert len(stderr.strip().splitlines()) <= 1, stderr


@pytest.fixture(scope="module")
def scene_arrays(tmp_path_factory) -> dict[str, np.ndarray]:
    path = demo_room(32, 24).save(tmp_path_factory.mktemp("scene") / "room.npz")
    return dict(np.load(path))


# -- scenes ---------------------------------------------------------------------------------


def filled(shape: tuple[int, ...], kind: type, fill: float) -> np.ndarray:
    with np.errstate(invalid="ignore", over="ignore"):  # nan → int is what we want here
        return np.full(shape, fill, dtype=np.float64).astype(kind)


arrays = st.one_of(
    st.builds(
        filled,
        st.lists(st.integers(0, 5), max_size=3).map(tuple),
        st.sampled_from([np.float32, np.float64, np.int32, np.uint8, np.bool_]),
        st.sampled_from([0, 1, -1, 3.5, float("nan"), float("inf"), 1e30]),
    ),
    st.text(max_size=20).map(np.asarray),
)


@FUZZ
@given(data=st.data())
def test_property_a_damaged_scene_is_rendered_or_refused_in_one_line(data, scene_arrays, tmp_path):
    fields = dict(scene_arrays)
    for name in data.draw(st.lists(st.sampled_from(sorted(fields)), max_size=3, unique=True)):
        if data.draw(st.booleans()):
            fields[name] = data.draw(arrays)
        else:
            del fields[name]
    path = tmp_path / "scene.npz"
    np.savez(path, **fields)
    for command in (["info", str(path)], ["render", str(path), "-o", str(tmp_path / "v.png")]):
        code, _, stderr = (
            run_cli(*command, "--size", "64") if command[0] == "render" else run_cli(*command)
        )
        assert_clean(code, stderr)


@pytest.mark.parametrize(
    "version", [np.array([1, 2]), np.array("one"), np.array(1.5), np.array([[1]]), np.array(99)]
)
def test_a_bad_format_version_is_a_one_line_error(version, scene_arrays, tmp_path: Path):
    path = tmp_path / "scene.npz"
    np.savez(path, **{**scene_arrays, "format_version": version})
    code, _, stderr = run_cli("info", str(path))
    assert code == 2 and "format_version" in stderr
    assert_clean(code, stderr)


@FUZZ
@given(payload=st.binary(max_size=300))
def test_property_random_bytes_as_a_scene_image_or_trajectory(payload, tmp_path):
    for name, command in (
        ("scene.npz", ["info"]),
        ("image.png", ["reconstruct", "--backend", "colmap", "-o", str(tmp_path / "s.npz")]),
        ("trajectory.json", ["show"]),
        ("config.yaml", ["train", "--config"]),
        ("predictions.jsonl", ["score", "--benchmark", "blink"]),
    ):
        path = tmp_path / name
        path.write_bytes(payload)
        if command[0] == "reconstruct":
            code, _, stderr = run_cli(*command[:1], str(path), str(path), *command[1:])
        elif command[0] == "score":
            code, _, stderr = run_cli("score", str(path), *command[1:])
        else:
            code, _, stderr = run_cli(*command, str(path))
        assert_clean(code, stderr)


# -- JSONL and YAML -------------------------------------------------------------------------

prediction_rows = st.fixed_dictionaries(
    {},
    optional={
        "id": JSON_VALUES,
        "output": JSON_VALUES | st.sampled_from(["<answer>A</answer>", "(B)", "C. yes"]),
        "answer": JSON_VALUES | st.sampled_from(["A", "(B)", "c"]),
        "options": JSON_VALUES | st.just(["left", "right"]) | st.just({"A": "x", "B": "y"}),
        "category": JSON_VALUES,
    },
)


@FUZZ
@given(
    rows=st.lists(prediction_rows | JSON_VALUES, min_size=1, max_size=4),
    benchmark=st.sampled_from(["blink", "mindcube", "vsibench", "foo"]),
)
def test_property_any_predictions_file_is_scored_or_refused(rows, benchmark, tmp_path):
    path = tmp_path / "predictions.jsonl"
    path.write_text("".join(json.dumps(row) + "\n" for row in rows))
    code, _, stderr = run_cli(
        "score", str(path), "--benchmark", benchmark, "--data-dir", str(tmp_path / "none")
    )
    assert_clean(code, stderr)


config_values = st.fixed_dictionaries(
    {},
    optional={
        key: JSON_VALUES | st.sampled_from([0, -1, "eight", "3", True, 1.5, None])
        for key in (
            "num_generations",
            "max_renders",
            "global_batch_size",
            "gradient_accumulation_steps",
            "learning_rate",
            "render_size",
            "views",
            "extra",
            "max_completion_length",
        )
    },
)


@FUZZ
@given(values=config_values | JSON_VALUES)
def test_property_any_training_config_is_checked_before_training(values, tmp_path):
    import yaml

    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(values))
    code, _, stderr = run_cli(
        "train", "--config", str(path), "--data", str(tmp_path / "missing.jsonl")
    )
    # Nothing trains here: every config either fails its checks or finds no data, in one line.
    assert_clean(code, stderr, allowed=(2,))


@pytest.mark.parametrize(
    "text",
    [
        "a: [1",
        "a:\n\tb: 1",
        "model: !!python/object/apply:os.system ['echo pwned']",
        "num_generations: 0",
        "num_generations: eight",
        "max_renders: '3'",
    ],
)
def test_bad_training_configs_are_one_line_errors(text, tmp_path: Path):
    path = tmp_path / "config.yaml"
    path.write_text(text)
    code, stdout, stderr = run_cli("train", "--config", str(path))
    assert code == 2 and stderr.startswith("error: ") and "pwned" not in stdout + stderr
    assert_clean(code, stderr)


# -- flags ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args",
    [
        ["--size", "100000"],
        ["--size", "0"],
        ["--azimuth", "nan"],
        ["--elevation", "1e400"],
        ["--camera", "99"],
        ["--camera", "-1"],
        ["--mode", "orbit"],
        ["--zoom", "0"],
    ],
)
def test_render_flags_out_of_range_are_one_line_errors(args, scene_arrays, tmp_path: Path):
    path = tmp_path / "scene.npz"
    np.savez(path, **scene_arrays)
    code, _, stderr = run_cli("render", str(path), "-o", str(tmp_path / "v.png"), *args)
    assert code == 2 and stderr.startswith("error: ")
    assert_clean(code, stderr)
    assert not (tmp_path / "v.png").exists()


@pytest.mark.parametrize(
    "args",
    [
        ["--limit", "-1"],
        ["--runs", "0"],
        ["--concurrency", "0"],
        ["--temperature", "nan"],
        ["--timeout", "-5"],
        ["--max-renders", "-1"],
    ],
)
def test_eval_flags_that_would_silently_misbehave_are_refused(args, tmp_path: Path):
    code, _, stderr = run_cli(
        "eval",
        "--benchmark",
        "mindcube",
        "--model",
        "openai:m@http://127.0.0.1:9/v1",
        "--out",
        str(tmp_path / "run"),
        *args,
    )
    # The flag itself is refused (not some later failure, such as the missing data set).
    assert code == 2 and stderr.startswith("error: ") and args[0] in stderr
    assert_clean(code, stderr)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "damage",
    [
        lambda lines: [*lines[:2], '{"id": "among_group9_q0", "questi', *lines[2:]],
        lambda lines: [*lines, json.dumps({"id": "among_x", "question": "q", "gt_answer": "A"})],
    ],
    ids=["broken-line", "no-images"],
)
def test_eval_on_a_damaged_mindcube_table_is_a_one_line_error(damage, tmp_path: Path):
    from .bench.fixtures import mindcube_folder

    root = mindcube_folder(tmp_path / "mc", per_setting=2)
    table = root / "data" / "raw" / "MindCube_tinybench.jsonl"
    table.write_text("\n".join(damage(table.read_text().splitlines())) + "\n")
    code, _, stderr = run_cli(
        "eval",
        "--benchmark",
        "mindcube",
        "--model",
        "openai:m@http://127.0.0.1:9/v1",
        "--out",
        str(tmp_path / "run"),
        "--data-dir",
        str(root),
        "--policy",
        "no-tools",
    )
    assert code == 2 and "MindCube_tinybench.jsonl" in stderr
    assert_clean(code, stderr)
