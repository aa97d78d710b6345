"""Loaders on small folders written in the upstream formats; seeded subsets."""

from __future__ import annotations

from pathlib import Path

import pytest

from think3d.bench import load_benchmark, parse_inline_options, seeded_subset
from think3d.bench.datasets import mindcube_setting
from think3d.errors import MissingDataError

from .fixtures import blink_folder, mindcube_folder, vsibench_folder


def test_mindcube_settings_options_and_answers(tmp_path: Path):
    samples = load_benchmark(
        "mindcube", "tiny", mindcube_folder(tmp_path / "mc"), work_dir=tmp_path / "work"
    )
    assert {s.category for s in samples} == {"among", "around", "rotation"}
    assert sum(s.category == "around" for s in samples) == 42  # around + aroundnew
    assert not any(s.id.startswith("other") for s in samples)
    first = samples[0]
    assert first.options == {"A": "left", "B": "right", "C": "behind", "D": "in front"}
    assert first.answer in "ABCD" and len(first.images) == 2
    assert all(Path(p).is_file() for p in first.images)
    assert len(first.load_images()) == 2


def test_mindcube_from_the_zip(tmp_path: Path):
    samples = load_benchmark(
        "mindcube", "tiny", mindcube_folder(tmp_path / "z", zipped=True), work_dir=tmp_path / "work"
    )
    assert len(samples) == 3 * 42 and Path(samples[5].images[1]).is_file()


def test_sample_40_is_40_per_setting_and_reproducible(tmp_path: Path):
    folder = mindcube_folder(tmp_path / "mc")
    first = load_benchmark("mindcube", "sample-40", folder, work_dir=tmp_path / "w")
    again = load_benchmark("mindcube", "sample-40", folder, work_dir=tmp_path / "w")
    assert [s.id for s in first] == [s.id for s in again]
    assert len(first) == 120
    assert {c: sum(s.category == c for s in first) for c in ("among", "around", "rotation")} == {
        "among": 40,
        "around": 40,
        "rotation": 40,
    }


def test_seeded_subset_depends_on_seed_not_order(tmp_path: Path):
    samples = load_benchmark(
        "mindcube", "tiny", mindcube_folder(tmp_path / "mc"), work_dir=tmp_path / "w"
    )
    a = [s.id for s in seeded_subset(samples, 10, seed=1)]
    b = [s.id for s in seeded_subset(list(reversed(samples)), 10, seed=1)]
    c = [s.id for s in seeded_subset(samples, 10, seed=2)]
    assert a == b and a != c


def test_blink_parquet(tmp_path: Path):
    samples = load_benchmark(
        "blink", "val", blink_folder(tmp_path / "blink"), work_dir=tmp_path / "w"
    )
    assert [s.id for s in samples][:2] == [
        "val_Multi-view_Reasoning_1",
        "val_Multi-view_Reasoning_2",
    ]
    assert samples[0].answer == "B" and samples[2].answer == "A"
    assert samples[0].options == {"A": "left", "B": "right"}
    assert len(samples[0].images) == 2 and all(Path(p).is_file() for p in samples[0].images)
    assert samples[0].load_images()[0].shape == (48, 64, 3)


def test_vsibench_tasks_videos_and_frames(tmp_path: Path, shared_copy):
    video = shared_copy("video/house.mp4")
    samples = load_benchmark(
        "vsibench", "all", vsibench_folder(tmp_path / "vsi", video), work_dir=tmp_path / "w"
    )
    categories = {s.category for s in samples}
    assert categories == {
        "Route Plan",
        "Rel. Dir. (easy)",
        "Rel. Dir. (medium)",
        "Rel. Dir. (hard)",
        "Rel. Dist.",
        "App. Order",
    }  # no counting
    sample = samples[0]
    assert sample.options["A"] == "left" and not sample.options_in_question
    frames = sample.load_images()
    assert len(frames) == 7  # 7 frames, first and last included
    assert Path(sample.source["video"]).is_file()


def test_missing_data_offline_says_what_to_download(tmp_path: Path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hub"))
    monkeypatch.delenv("THINK3D_DATA_DIR", raising=False)
    with pytest.raises(MissingDataError) as error:
        load_benchmark("mindcube", "tiny")
    assert "huggingface.co/datasets/MLL-Lab/MindCube" in str(error.value)
    assert "--data-dir" in str(error.value)
    with pytest.raises(MissingDataError, match="does not exist"):
        load_benchmark("blink", "val", tmp_path / "absent")


def test_data_dir_from_the_environment(tmp_path: Path, monkeypatch):
    mindcube_folder(tmp_path / "data" / "mindcube")
    monkeypatch.setenv("THINK3D_DATA_DIR", str(tmp_path / "data"))
    assert len(load_benchmark("mindcube", "tiny", work_dir=tmp_path / "w")) == 126


@pytest.mark.parametrize(
    ("question", "options"),
    [
        ("Where? A. left B. right", {"A": "left", "B": "right"}),
        ("Pick:\n(A) left\n(B) right", {"A": "left", "B": "right"}),
        ("No options here.", {}),
        (
            "A. only one B. two C. three D. four",
            {"A": "only one", "B": "two", "C": "three", "D": "four"},
        ),
    ],
)
def test_inline_options(question, options):
    assert parse_inline_options(question) == options


def test_mindcube_setting_names():
    assert [
        mindcube_setting(i)
        for i in ("among_1", "around_2", "aroundnew_3", "rotation_4", "translation_5")
    ] == ["among", "around", "around", "rotation", None]


def test_the_old_paper_subset_name_says_where_mindcube_1k_is(tmp_path: Path):
    from think3d.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="tiny"):
        load_benchmark("mindcube", "paper", mindcube_folder(tmp_path / "mc"))


def test_mindcube_1k_is_the_whole_tinybench(tmp_path: Path):
    from .fixtures import mindcube_1k_folder

    folder = mindcube_1k_folder(tmp_path / "mc")
    samples = load_benchmark("mindcube", data_dir=folder, work_dir=tmp_path / "w")  # default
    assert len(samples) == 1050
    counts = {c: sum(s.category == c for s in samples) for c in ("among", "around", "rotation")}
    assert counts == {"among": 600, "around": 250, "rotation": 200}


def test_mindcube_raw_table_beside_a_zipped_data_folder(tmp_path: Path):
    zipped = mindcube_folder(tmp_path / "z", zipped=True)
    # The upstream repo also ships raw/*.jsonl unzipped; the images stay inside data.zip.
    import zipfile

    with zipfile.ZipFile(zipped / "data.zip") as bundle:
        table = bundle.read("data/raw/MindCube_tinybench.jsonl")
    (zipped / "raw").mkdir()
    (zipped / "raw" / "MindCube_tinybench.jsonl").write_bytes(table)
    samples = load_benchmark("mindcube", "tiny", zipped, work_dir=tmp_path / "work")
    assert len(samples) == 3 * 42 and all(Path(p).is_file() for p in samples[7].images)


def test_vsibench_reads_the_canonical_table_beside_per_task_tables(tmp_path: Path, shared_copy):
    import pyarrow.parquet as pq

    folder = vsibench_folder(tmp_path / "vsi", shared_copy("video/house.mp4"))
    table = pq.read_table(folder / "test-00000-of-00001.parquet")
    for task in ("route_planning", "obj_appearance_order"):  # the hub's per-task copies
        rows = [r for r in table.to_pylist() if r["question_type"] == task]
        import pyarrow as pa

        pq.write_table(pa.Table.from_pylist(rows), folder / f"test_{task}.parquet")
    samples = load_benchmark("vsibench", "all", folder, work_dir=tmp_path / "w")
    assert len(samples) == len({s.id for s in samples}) == 6 * 2
    (folder / "test-00001-of-00001.parquet").write_bytes(
        (folder / "test-00000-of-00001.parquet").read_bytes()
    )
    from think3d.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="more than once"):
        load_benchmark("vsibench", "all", folder, work_dir=tmp_path / "w")


def test_hub_patterns_fetch_the_vsi_videos():
    from think3d.bench.benchmarks import BENCHMARK_RECORDS

    for archive in ("arkitscenes.zip", "scannet.zip", "scannetpp.zip"):
        assert archive in BENCHMARK_RECORDS["vsibench"].hub_files


def test_prompts_list_the_options_once(tmp_path: Path, shared_copy):
    from think3d.agent.protocols import task_layout

    mindcube = load_benchmark(
        "mindcube", "tiny", mindcube_folder(tmp_path / "mc"), work_dir=tmp_path / "w1"
    )
    blink = load_benchmark("blink", "val", blink_folder(tmp_path / "b"), work_dir=tmp_path / "w2")
    vsi = load_benchmark(
        "vsibench",
        "all",
        vsibench_folder(tmp_path / "v", shared_copy("video/house.mp4")),
        work_dir=tmp_path / "w3",
    )
    for sample, option_line in (
        (mindcube[0], "D. in front"),
        (blink[0], "(B) right"),
        (vsi[0], "B. right"),
    ):
        text = task_layout(sample.question, sample.options, 2, sample.options_in_question)[0]
        assert text.count(option_line) == 1, text
