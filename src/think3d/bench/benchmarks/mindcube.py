"""MindCube (``MLL-Lab/MindCube``): the paper's MindCube-1K (the whole tinybench: 1,050
questions, among 600, around 250, rotation 200) and a seeded 40-per-setting sample; the report
columns are the three settings and the pooled Overall."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from think3d._json import read_jsonl
from think3d.answers import OFFICIAL_READERS, parse_inline_options
from think3d.bench.benchmarks.base import Benchmark
from think3d.bench.benchmarks.files import (
    data_folder,
    default_work_dir,
    extract_once,
    find_file,
    resolve_inside,
    text_field,
)
from think3d.bench.paper import MINDCUBE_COMPOSITION_NOTE
from think3d.bench.samples import Sample, seeded_subset
from think3d.bench.scoring import accuracy as percent
from think3d.errors import InvalidInputError, MissingDataError
from think3d.limits import echo

__all__ = ["MINDCUBE", "MINDCUBE_SUBSETS", "load_mindcube_table", "mindcube_setting"]

SAMPLE_PER_SETTING = 40
MINDCUBE_SUBSETS = ("tiny", "sample-40")
SUBSET_SEED = 0
SETTINGS = ("among", "around", "rotation")


def mindcube_setting(item_id: str) -> str | None:
    """``among``, ``around`` (also ``aroundnew``) or ``rotation`` from an id; else ``None``."""
    prefix = item_id.split("_", 1)[0].lower()
    if prefix == "aroundnew":
        return "around"
    return prefix if prefix in ("among", "around", "rotation") else None


def load_mindcube_table(
    table_name: str,
    data_dir: str | os.PathLike[str] | None = None,
    work_dir: str | os.PathLike[str] | None = None,
    *,
    counted_only: bool = True,
) -> list[Sample]:
    """The items of one MindCube JSONL (``MindCube_train.jsonl`` for RL); with
    ``counted_only=False`` also those outside the three settings (for scene exclusion)."""
    root = data_folder(MINDCUBE, data_dir)
    work = Path(work_dir) if work_dir else default_work_dir("mindcube")
    return _mindcube(root, work, table_name, counted_only)


def _load(root: Path, work: Path, subset: str) -> list[Sample]:
    samples = _mindcube(root, work)
    if subset == "sample-40":
        return seeded_subset(samples, SAMPLE_PER_SETTING, SUBSET_SEED, list(SETTINGS))
    return samples


def _mindcube(
    root: Path, work: Path, table_name: str = "MindCube_tinybench.jsonl", counted_only: bool = True
) -> list[Sample]:
    archive = root / "data.zip"
    if not any(root.rglob(table_name)) and archive.is_file():
        extract_once(archive, work)
        root = work
    table = find_file(root, table_name)
    bases = [root, root / "data", table.parent, table.parent.parent]
    items = read_jsonl(table)
    for number, item in enumerate(items, start=1):
        where = f"{table}: item {number}"
        text_field(item, "id", where)
        text_field(item, "question", where)
        text_field(item, "gt_answer", where)
        images = item.get("images")
        if (
            not isinstance(images, list)
            or not images
            or not all(isinstance(i, str) for i in images)
        ):
            raise InvalidInputError(f"{where}: 'images' must be a non-empty list of file names")
    if archive.is_file() and root != work:  # raw/*.jsonl beside a data.zip still zipped
        bases += [work, work / "data"]
        if items and resolve_inside(bases, items[0]["images"][0]) is None:
            extract_once(archive, work)
    samples = []
    for item in items:
        setting = mindcube_setting(item["id"])
        if setting is None and counted_only:
            continue
        images = []
        for relative in item["images"]:
            path = resolve_inside(bases, relative)
            if path is None:
                raise MissingDataError(
                    f"MindCube image {echo(relative)} not found under {root} (nor outside it: "
                    "image paths must stay inside the data folder)"
                )
            images.append(str(path))
        options = parse_inline_options(item["question"])
        samples.append(
            Sample(
                id=item["id"],
                images=tuple(images),
                question=item["question"],
                options=options,
                answer=item["gt_answer"].strip().strip("().").upper(),
                category=setting or "uncounted",
                source={"benchmark": "mindcube"},
                options_in_question=bool(options),
            )
        )
    return samples


def _overall(accuracy: dict[str, float], scores: Mapping[str, Sequence[float]]) -> None:
    # Pooled over questions, not the mean of the three settings: among has 600 of the 1,050
    # questions, and the paper's Overall weights it so.
    accuracy["Overall"] = percent([x for v in scores.values() for x in v])


MINDCUBE = Benchmark(
    name="mindcube",
    hub_repo="MLL-Lab/MindCube",
    hub_files=("data.zip", "*.jsonl"),
    subsets=MINDCUBE_SUBSETS,
    scoring_subset="tiny",
    load=_load,
    reader=OFFICIAL_READERS["mindcube"],
    columns=("Among", "Rotation", "Around", "Overall"),
    column_of={"among": "Among", "rotation": "Rotation", "around": "Around"},
    aggregate=_overall,
    derived_counts={"Overall": ()},
    category_of_id=mindcube_setting,
    retired_subsets={
        "paper": "subset 'paper' is gone: the paper's MindCube-1K is the whole tinybench, "
        "--subset tiny (the default); the 40-per-setting sample is --subset sample-40"
    },
    table_order=0,
    notes=(f"note: {MINDCUBE_COMPOSITION_NOTE}",),
)
