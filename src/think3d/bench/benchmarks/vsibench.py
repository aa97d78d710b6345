"""VSI-Bench (``nyu-visionx/VSI-Bench``): the paper's four multiple-choice tasks, ``tiny`` (50
per task, seeded) or ``all``, each question over 7 frames of its scene's video; VSI's own
aggregation (the three direction levels are one task, Avg weighs tasks equally)."""

from __future__ import annotations

import statistics
import zipfile
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from think3d._io import inside, safe_name
from think3d._json import read_jsonl
from think3d.answers import OFFICIAL_READERS
from think3d.bench.benchmarks.base import Benchmark
from think3d.bench.benchmarks.files import read_parquet, resolve_inside, text_field
from think3d.bench.samples import Sample, seeded_subset
from think3d.errors import InvalidInputError, MissingDataError
from think3d.limits import echo

__all__ = ["VSIBENCH", "VSI_FRAMES", "VSI_TASKS"]

VSI_TASKS = {  # question_type → report category
    "route_planning": "Route Plan",
    "object_rel_direction_easy": "Rel. Dir. (easy)",
    "object_rel_direction_medium": "Rel. Dir. (medium)",
    "object_rel_direction_hard": "Rel. Dir. (hard)",
    "object_rel_distance": "Rel. Dist.",
    "obj_appearance_order": "App. Order",
}
VSI_FRAMES = 7
VSI_PER_TASK = 50
SUBSET_SEED = 0
_REL_DIR = ("Rel. Dir. (easy)", "Rel. Dir. (medium)", "Rel. Dir. (hard)")
_TASK_COLUMNS = ("Route Plan", "Rel. Dir.", "Rel. Dist.", "App. Order")


def _load(root: Path, work: Path, subset: str) -> list[Sample]:
    samples = _vsibench(root, work)
    if subset == "all":
        return samples
    return seeded_subset(samples, VSI_PER_TASK, SUBSET_SEED, sorted(set(VSI_TASKS.values())))


def _aggregate(accuracy: dict[str, float], scores: Mapping[str, Sequence[float]]) -> None:
    # VSI-Bench's own aggregation: its three direction levels are one task, and the average
    # weighs tasks equally whatever their sizes.
    levels = [accuracy[c] for c in _REL_DIR if c in accuracy]
    if levels:
        accuracy["Rel. Dir."] = statistics.fmean(levels)
    tasks = [accuracy[c] for c in _TASK_COLUMNS if c in accuracy]
    if tasks:
        accuracy["Avg"] = statistics.fmean(tasks)


def _vsi_rows(root: Path) -> list[dict[str, Any]]:
    """The canonical question table: ``test-*.parquet`` shards, else ``test.parquet``, else
    ``test.jsonl``. The per-task (``test_<task>.parquet``) and debiased/pruned tables beside it
    repeat the same questions and are never read; duplicate ids are refused."""
    shards = sorted(root.glob("test-*.parquet"))
    if shards:
        rows = read_parquet(shards, root)
    elif (root / "test.parquet").is_file():
        rows = read_parquet([root / "test.parquet"], root)
    elif (root / "test.jsonl").is_file():
        rows = read_jsonl(root / "test.jsonl")
    else:
        raise MissingDataError(
            f"{root}: VSI-Bench's question table (test-00000-of-00001.parquet, test.parquet or "
            "test.jsonl) is not there; is this the right --data-dir?"
        )
    for number, row in enumerate(rows, start=1):
        for key in ("id", "question_type", "question", "ground_truth", "dataset", "scene_name"):
            text_field(row, key, f"VSI-Bench row {number}")
    counts = Counter(row["id"] for row in rows)
    repeated = [key for key, count in counts.items() if count > 1]
    if repeated:
        raise InvalidInputError(
            f"{root}: VSI-Bench question ids occur more than once ({len(repeated)} ids, e.g. "
            f"{repeated[0]}); the table is not the canonical one"
        )
    return rows


def _vsibench(root: Path, work: Path) -> list[Sample]:
    rows = _vsi_rows(root)
    samples = []
    for row in rows:
        category = VSI_TASKS.get(row["question_type"])
        if category is None:
            continue  # numeric and other tasks are not in the paper's tiny subset
        options = {}
        listed = row.get("options") or []
        if not isinstance(listed, list | tuple):
            raise InvalidInputError(f"VSI-Bench {row['id']}: 'options' must be a list")
        for text in listed:
            letter, _, rest = str(text).partition(".")
            options[letter.strip()] = rest.strip()
        video = _vsi_video(root, work, row["dataset"], row["scene_name"])
        samples.append(
            Sample(
                id=str(row["id"]),
                images=(),
                question=row["question"],  # the options follow under "Options:" (VSI's layout)
                options=options,
                answer=str(row["ground_truth"]).strip().upper(),
                category=category,
                source={
                    "benchmark": "vsibench",
                    "question_type": row["question_type"],
                    "scene": row["scene_name"],
                    "dataset": row["dataset"],
                    "video": str(video),
                },
                frames=_frame_sampler(video),
            )
        )
    return samples


def _frame_sampler(video: Path):
    def frames() -> list[Any]:
        from think3d.images import sample_video_frames

        return sample_video_frames(video, VSI_FRAMES)

    return frames


def _vsi_video(root: Path, work: Path, dataset: str, scene: str) -> Path:
    """The scene's mp4, from ``root/<dataset>/<scene>.mp4`` or extracted from ``<dataset>.zip``."""
    # Read only inside the data folder; extract under names derived from the fields, never
    # chosen by them (scene_name="../../x" must not pick where the video is written).
    direct = resolve_inside([root], f"{dataset}/{scene}.mp4")
    if direct is not None:
        return direct
    target = work / "videos" / safe_name(dataset) / f"{safe_name(scene)}.mp4"
    if target.is_file():
        return target
    archive = inside(root, f"{dataset}.zip")
    if not archive.is_file():
        raise MissingDataError(
            f"VSI-Bench video {echo(dataset)}/{echo(scene)}.mp4 not found in {root}"
        )
    with zipfile.ZipFile(archive) as bundle:
        member = next(
            (n for n in bundle.namelist() if n.endswith(f"/{scene}.mp4") or n == f"{scene}.mp4"),
            None,
        )
        if member is None:
            raise MissingDataError(f"{archive} has no {echo(scene)}.mp4")
        target.parent.mkdir(parents=True, exist_ok=True)
        temporary = target.with_suffix(".part")
        with bundle.open(member) as source, temporary.open("wb") as sink:
            sink.write(source.read())
        temporary.replace(target)
    return target


VSIBENCH = Benchmark(
    name="vsibench",
    hub_repo="nyu-visionx/VSI-Bench",
    # The question table and the three video archives (the videos live only in the zips).
    hub_files=(
        "test-*.parquet",
        "test.parquet",
        "test.jsonl",
        "arkitscenes.zip",
        "scannet.zip",
        "scannetpp.zip",
    ),
    subsets=("tiny", "all"),
    scoring_subset="all",
    load=_load,
    reader=OFFICIAL_READERS["vsibench"],
    columns=(*_TASK_COLUMNS, "Avg"),
    aggregate=_aggregate,
    derived_counts={"Rel. Dir.": _REL_DIR, "Avg": _TASK_COLUMNS},
    video_frames=True,
    beside=("blink", "Multi-view", "BLINK MV"),
    table_order=1,
)
