"""Benchmark loaders: MindCube, BLINK Multi-view Reasoning, VSI-Bench (tiny).

Each loader reads the upstream files as published (JSONL, parquet, zip + mp4) from a local
folder: ``--data-dir``, else ``$THINK3D_DATA_DIR/<benchmark>``; when neither exists it fetches
the Hugging Face dataset repo through ``huggingface_hub`` (its cache; ``HF_HUB_OFFLINE``
respected), and otherwise fails with what to download where.
"""

from __future__ import annotations

import os
import zipfile
from collections import Counter
from pathlib import Path
from typing import Any

from think3d._io import inside, safe_name
from think3d._json import read_jsonl
from think3d.answers import lettered, parse_inline_options
from think3d.bench.samples import Sample, seeded_subset
from think3d.errors import InvalidInputError, MissingDataError, MissingDependencyError
from think3d.images import decode_image, save_image
from think3d.limits import echo

__all__ = [
    "BENCHMARKS",
    "HUB_REPOS",
    "VSI_TASKS",
    "dataset_root",
    "load_benchmark",
    "load_mindcube_table",
    "mindcube_setting",
    "parse_inline_options",
]

BENCHMARKS = ("mindcube", "blink", "vsibench")
HUB_REPOS = {
    "mindcube": "MLL-Lab/MindCube",
    "blink": "BLINK-Benchmark/BLINK",
    "vsibench": "nyu-visionx/VSI-Bench",
}
_HUB_PATTERNS = {
    "mindcube": ["data.zip", "*.jsonl"],
    "blink": ["Multi-view_Reasoning/*"],
    # The question table and the three video archives (the videos live only in the zips).
    "vsibench": [
        "test-*.parquet",
        "test.parquet",
        "test.jsonl",
        "arkitscenes.zip",
        "scannet.zip",
        "scannetpp.zip",
    ],
}
VSI_TASKS = {  # question_type → report category
    "route_planning": "Route Plan",
    "object_rel_direction_easy": "Rel. Dir. (easy)",
    "object_rel_direction_medium": "Rel. Dir. (medium)",
    "object_rel_direction_hard": "Rel. Dir. (hard)",
    "object_rel_distance": "Rel. Dist.",
    "obj_appearance_order": "App. Order",
}
VSI_FRAMES = 7
SAMPLE_PER_SETTING = 40
MINDCUBE_SUBSETS = ("tiny", "sample-40")
VSI_PER_TASK = 50
SUBSET_SEED = 0


def mindcube_setting(item_id: str) -> str | None:
    """``among``, ``around`` (also ``aroundnew``) or ``rotation`` from an id; else ``None``."""
    prefix = item_id.split("_", 1)[0].lower()
    if prefix == "aroundnew":
        return "around"
    return prefix if prefix in ("among", "around", "rotation") else None


def dataset_root(benchmark: str, data_dir: str | os.PathLike[str] | None = None) -> Path:
    """The folder holding a benchmark's upstream files (see the module docstring)."""
    if benchmark not in BENCHMARKS:
        raise InvalidInputError(
            f"benchmark: {benchmark!r} is unknown; use one of {', '.join(BENCHMARKS)}"
        )
    if data_dir is not None:
        root = Path(data_dir)
        if not root.is_dir():
            raise MissingDataError(f"--data-dir {root} does not exist")
        return root
    if os.environ.get("THINK3D_DATA_DIR"):
        root = Path(os.environ["THINK3D_DATA_DIR"]) / benchmark
        if root.is_dir():
            return root
    repo = HUB_REPOS[benchmark]
    try:
        from huggingface_hub import snapshot_download

        return Path(
            snapshot_download(
                repo_id=repo, repo_type="dataset", allow_patterns=_HUB_PATTERNS[benchmark]
            )
        )
    except ImportError as exc:
        raise MissingDependencyError("pip install 'think3d[recon]' (huggingface_hub)") from exc
    except Exception as exc:  # offline, no network: one actionable message
        raise MissingDataError(
            f"{benchmark}: the data is not available ({type(exc).__name__}); download the "
            f"dataset https://huggingface.co/datasets/{repo} into a folder and pass "
            f"--data-dir FOLDER, or set THINK3D_DATA_DIR (with a {benchmark}/ subfolder)"
        ) from None


def load_benchmark(
    benchmark: str,
    subset: str = "tiny",
    data_dir: str | os.PathLike[str] | None = None,
    work_dir: str | os.PathLike[str] | None = None,
) -> list[Sample]:
    """All samples of a benchmark subset.

    Subsets: MindCube ``tiny``, the paper's MindCube-1K (the whole tinybench: 1,050 questions,
    among 600, around 250, rotation 200), and ``sample-40`` (40 per setting, seeded: for quick
    runs, not a paper setting); BLINK ``val`` (133; the test answers are hidden); VSI-Bench
    ``tiny`` (50 per task) and ``all``. The seeded subsets are chosen by
    :func:`~think3d.bench.samples.seeded_subset` (seed 0).
    ``work_dir`` receives extracted images and videos (default: next to the cache).
    """
    root = dataset_root(benchmark, data_dir)
    work = Path(work_dir) if work_dir else _default_work_dir(benchmark)
    if benchmark == "mindcube":
        if subset == "paper":
            raise InvalidInputError(
                "subset 'paper' is gone: the paper's MindCube-1K is the whole tinybench, "
                "--subset tiny (the default); the 40-per-setting sample is --subset sample-40"
            )
        _expect_subset(subset, MINDCUBE_SUBSETS)
        samples = _mindcube(root, work)
        if subset == "sample-40":
            return seeded_subset(
                samples, SAMPLE_PER_SETTING, SUBSET_SEED, ["among", "around", "rotation"]
            )
        return samples
    if benchmark == "blink":
        _expect_subset(subset, ("val", "tiny"))
        return _blink(root, work)
    _expect_subset(subset, ("tiny", "all"))
    samples = _vsibench(root, work)
    return (
        samples
        if subset == "all"
        else seeded_subset(samples, VSI_PER_TASK, SUBSET_SEED, sorted(set(VSI_TASKS.values())))
    )


def load_mindcube_table(
    table_name: str,
    data_dir: str | os.PathLike[str] | None = None,
    work_dir: str | os.PathLike[str] | None = None,
    *,
    counted_only: bool = True,
) -> list[Sample]:
    """The items of one MindCube JSONL (``MindCube_train.jsonl`` for RL); with
    ``counted_only=False`` also those outside the three settings (for scene exclusion)."""
    root = dataset_root("mindcube", data_dir)
    work = Path(work_dir) if work_dir else _default_work_dir("mindcube")
    return _mindcube(root, work, table_name, counted_only)


def _expect_subset(subset: str, allowed: tuple[str, ...]) -> None:
    if subset not in allowed:
        raise InvalidInputError(f"subset: {subset!r}; use one of {', '.join(allowed)}")


def _default_work_dir(benchmark: str) -> Path:
    from think3d.recon.cache import default_cache_dir

    return default_cache_dir() / "benchmarks" / benchmark


def _find(root: Path, name: str) -> Path:
    for candidate in [root / name, *sorted(root.rglob(name))]:
        if candidate.is_file():
            return candidate
    raise MissingDataError(f"{root}: {name} not found; is this the right --data-dir?")


def _mindcube(
    root: Path, work: Path, table_name: str = "MindCube_tinybench.jsonl", counted_only: bool = True
) -> list[Sample]:
    archive = root / "data.zip"
    if not any(root.rglob(table_name)) and archive.is_file():
        _extract_once(archive, work)
        root = work
    table = _find(root, table_name)
    bases = [root, root / "data", table.parent, table.parent.parent]
    items = read_jsonl(table)
    for number, item in enumerate(items, start=1):
        where = f"{table}: item {number}"
        _text(item, "id", where)
        _text(item, "question", where)
        _text(item, "gt_answer", where)
        images = item.get("images")
        if (
            not isinstance(images, list)
            or not images
            or not all(isinstance(i, str) for i in images)
        ):
            raise InvalidInputError(f"{where}: 'images' must be a non-empty list of file names")
    if archive.is_file() and root != work:  # raw/*.jsonl beside a data.zip still zipped
        bases += [work, work / "data"]
        if items and _resolve(bases, items[0]["images"][0]) is None:
            _extract_once(archive, work)
    samples = []
    for item in items:
        setting = mindcube_setting(item["id"])
        if setting is None and counted_only:
            continue
        images = []
        for relative in item["images"]:
            path = _resolve(bases, relative)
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


def _extract_once(archive: Path, work: Path) -> None:
    """Extract ``archive`` into ``work`` unless an earlier run did (a marker says so)."""
    marker = work / f".{archive.name}.extracted"
    if marker.is_file():
        return
    with zipfile.ZipFile(archive) as bundle:
        bundle.extractall(work)
    marker.write_text(str(archive.stat().st_size))


def _resolve(bases: list[Path], relative: str) -> Path | None:
    """The first ``base/relative`` that is a file inside its base (never ``../`` out of it)."""
    for base in bases:
        try:
            path = inside(base, relative)
        except InvalidInputError:
            continue
        if path.is_file():
            return path
    return None


def _text(row: Any, key: str, where: str) -> str:
    """A data set's field that must be text (numbers, as some tables store ids, are read as
    text); anything else names the row and the field."""
    value = row.get(key) if isinstance(row, dict) else None
    if isinstance(value, int | float) and not isinstance(value, bool):
        value = str(value)
        row[key] = value
    if not isinstance(value, str):
        raise InvalidInputError(f"{where}: field {key!r} must be text, got {echo(value)}")
    return value


def _blink(root: Path, work: Path) -> list[Sample]:
    table = _read_table(
        sorted((root / "Multi-view_Reasoning").glob("val*.parquet"))
        or sorted(root.rglob("val*.parquet")),
        root,
    )
    images_dir = work / "images"
    images_dir.mkdir(parents=True, exist_ok=True)
    samples = []
    for number, row in enumerate(table, start=1):
        where = f"BLINK Multi-view row {number}"
        idx, prompt, answer = (_text(row, key, where) for key in ("idx", "prompt", "answer"))
        paths = []
        for key in ("image_1", "image_2", "image_3", "image_4"):
            image = row.get(key)
            if not image:
                continue
            # Named from idx, never by it: idx="../../x" must not choose where files go.
            path = images_dir / f"{safe_name(idx)}_{key}.png"
            if not path.is_file():
                _save_image_bytes(image, path, f"{where} ({key})")
            paths.append(str(path))
        choices = row.get("choices") or []
        if not isinstance(choices, list | tuple):
            raise InvalidInputError(f"{where}: 'choices' must be a list, got {echo(choices)}")
        options = lettered([str(c) for c in choices])
        samples.append(
            Sample(
                id=idx,
                images=tuple(paths),
                question=prompt,
                options=options,
                answer=answer.strip("() ").upper(),
                category="Multi-view",
                source={"benchmark": "blink"},
                options_in_question=True,  # BLINK's prompt lists "(A) left" "(B) right"
            )
        )
    return samples


def _save_image_bytes(image: Any, path: Path, name: str) -> None:
    data = image.get("bytes") if isinstance(image, dict) else image
    if not isinstance(data, bytes):
        raise InvalidInputError(f"{name}: not image bytes")
    save_image(decode_image(data, name), path)


def _read_table(paths: list[Path], root: Path) -> list[dict[str, Any]]:
    if not paths:
        raise MissingDataError(f"{root}: no parquet table found; is this the right --data-dir?")
    try:
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise MissingDependencyError(
            "reading benchmarks needs pyarrow: pip install 'think3d[bench]'"
        ) from exc
    rows: list[dict[str, Any]] = []
    for path in paths:
        try:
            rows += pq.read_table(path).to_pylist()
        except Exception as exc:  # pyarrow raises its own types for a damaged file
            raise InvalidInputError(f"{path}: not a readable parquet table ({exc})") from None
    return rows


def _vsi_rows(root: Path) -> list[dict[str, Any]]:
    """The canonical question table: ``test-*.parquet`` shards, else ``test.parquet``, else
    ``test.jsonl``. The per-task (``test_<task>.parquet``) and debiased/pruned tables beside it
    repeat the same questions and are never read; duplicate ids are refused."""
    shards = sorted(root.glob("test-*.parquet"))
    if shards:
        rows = _read_table(shards, root)
    elif (root / "test.parquet").is_file():
        rows = _read_table([root / "test.parquet"], root)
    elif (root / "test.jsonl").is_file():
        rows = read_jsonl(root / "test.jsonl")
    else:
        raise MissingDataError(
            f"{root}: VSI-Bench's question table (test-00000-of-00001.parquet, test.parquet or "
            "test.jsonl) is not there; is this the right --data-dir?"
        )
    for number, row in enumerate(rows, start=1):
        for key in ("id", "question_type", "question", "ground_truth", "dataset", "scene_name"):
            _text(row, key, f"VSI-Bench row {number}")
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
    direct = _resolve([root], f"{dataset}/{scene}.mp4")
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
