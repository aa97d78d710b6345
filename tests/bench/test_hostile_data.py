"""Nothing read from a data set chooses where a file is written; bad rows are one-line errors."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from think3d.bench import load_benchmark
from think3d.errors import InvalidInputError, MissingDataError

from .fixtures import mindcube_folder, png_bytes, vsibench_folder


def files_under(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_file()}


def blink_table(root: Path, idxs: list[str]) -> Path:
    rows = [
        {
            "idx": idx,
            "image_1": {"bytes": png_bytes(k), "path": None},
            "image_2": {"bytes": png_bytes(k + 50), "path": None},
            "choices": ["left", "right"],
            "answer": "(A)",
            "prompt": "Left or right?\n(A) left\n(B) right",
        }
        for k, idx in enumerate(idxs)
    ]
    folder = root / "Multi-view_Reasoning"
    folder.mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(rows), folder / "val-00000-of-00001.parquet")
    return root


def test_blink_idx_never_chooses_where_images_are_written(tmp_path: Path):
    sandbox = tmp_path / "sandbox"
    data, work = sandbox / "data", sandbox / "work"
    escape = tmp_path / "escaped"
    idxs = ["../../../../escaped/X", str(escape / "absolute"), "a/b", "a_b", "..", ""]
    blink_table(data, idxs)
    before = files_under(tmp_path)
    samples = load_benchmark("blink", "val", data, work_dir=work)
    written = files_under(tmp_path) - before
    assert [s.id for s in samples] == idxs
    assert len(written) == 2 * len(idxs)  # "a/b" and "a_b" do not share files
    assert all(p.resolve().is_relative_to(work.resolve()) for p in written)
    assert not escape.exists()
    assert all(Path(path).is_file() for s in samples for path in s.images)


def test_vsi_scene_and_dataset_never_choose_where_videos_are_written(tmp_path: Path, shared_copy):
    video = shared_copy("video/house.mp4")
    data = vsibench_folder(tmp_path / "sandbox" / "data", video, per_task=1)
    table = pq.read_table(data / "test-00000-of-00001.parquet").to_pylist()
    for row in table:
        row["scene_name"] = "../../../escaped/scene"
    pq.write_table(pa.Table.from_pylist(table), data / "test-00000-of-00001.parquet")
    with zipfile.ZipFile(data / "arkitscenes.zip", "w") as bundle:
        bundle.writestr("arkitscenes/../../../escaped/scene.mp4", video.read_bytes())
    work = tmp_path / "sandbox" / "work"
    samples = load_benchmark("vsibench", "all", data, work_dir=work)
    videos = {Path(s.source["video"]).resolve() for s in samples}
    assert len(videos) == 1 and next(iter(videos)).is_relative_to(work.resolve())
    assert not (tmp_path / "escaped").exists()
    # A dataset field that leaves the data folder is refused, naming the path.
    for row in table:
        row["dataset"] = "../../elsewhere"
    pq.write_table(pa.Table.from_pylist(table), data / "test-00000-of-00001.parquet")
    with pytest.raises(InvalidInputError, match="outside"):
        load_benchmark("vsibench", "all", data, work_dir=tmp_path / "w2")


def table_path(root: Path) -> Path:
    return root / "data" / "raw" / "MindCube_tinybench.jsonl"


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda lines: [*lines[:3], '{"id": "among_group9_q0", "questi', *lines[3:]], r":4: not"),
        (lambda lines: [*lines[:1], "[1, 2]", *lines[1:]], r":2: each line must be"),
        (
            lambda lines: [
                *lines,
                json.dumps({"id": "among_x", "question": "q", "gt_answer": "A"}),
            ],
            "'images' must be",
        ),
        (
            lambda lines: [*lines, json.dumps({"id": 5, "question": None, "images": ["a.png"]})],
            "'question' must be text",
        ),
        (lambda lines: ["[" * 100_000, *lines], "nested too deeply"),
        (lambda lines: [*lines, '{"id": ' + "9" * 5000 + "}"], "too many digits"),
    ],
)
def test_broken_mindcube_lines_are_errors_that_name_the_line(damage, message, tmp_path: Path):
    root = mindcube_folder(tmp_path / "mc", per_setting=2)
    lines = table_path(root).read_text().splitlines()
    table_path(root).write_text("\n".join(damage(lines)) + "\n")
    with pytest.raises(InvalidInputError, match=message):
        load_benchmark("mindcube", "tiny", root, work_dir=tmp_path / "w")


def test_mindcube_image_paths_cannot_leave_the_data_folder(tmp_path: Path):
    root = mindcube_folder(tmp_path / "mc", per_setting=2)
    outside = tmp_path / "secret.png"
    outside.write_bytes(png_bytes(3))
    items = [json.loads(line) for line in table_path(root).read_text().splitlines()]
    items[0]["images"] = ["../../secret.png", str(outside)]
    table_path(root).write_text("".join(json.dumps(i) + "\n" for i in items))
    with pytest.raises(MissingDataError, match="inside the data folder"):
        load_benchmark("mindcube", "tiny", root, work_dir=tmp_path / "w")
