"""Training data for Think3D-RL: MindCube training items, minus every evaluation scene, with
their reconstructions precomputed in the shared cache.

A *scene* is the set of folders holding an item's images; an item is dropped when any of its
image folders also holds images of an evaluation item (the authors' set shares about 30
scenes with the tinybench). The sample is seeded and its ids are saved.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from think3d._io import atomic_write_text
from think3d._json import read_jsonl
from think3d.bench.samples import Sample, seeded_subset, write_ids
from think3d.errors import InvalidInputError
from think3d.recon.base import Reconstructor

__all__ = [
    "BuiltData",
    "TrainingSet",
    "build_data",
    "build_training_set",
    "missing_scenes",
    "read_rows",
    "scene_folders",
    "write_rows",
]


def scene_folders(sample: Sample) -> set[str]:
    """The folders of a sample's images: its scene identity."""
    return {Path(path).parent.as_posix() for path in sample.images}


@dataclass(frozen=True)
class TrainingSet:
    samples: list[Sample]
    excluded: int
    pool: int


def build_training_set(
    train: Sequence[Sample], evaluation: Sequence[Sample], *, size: int = 977, seed: int = 0
) -> TrainingSet:
    """``size`` training samples (seeded), none sharing a scene with ``evaluation``."""
    held_out = set().union(*(scene_folders(s) for s in evaluation)) if evaluation else set()
    eligible = [s for s in train if not scene_folders(s) & held_out]
    if len(eligible) < size:
        raise InvalidInputError(
            f"size: only {len(eligible)} training items remain after excluding evaluation "
            f"scenes; ask for at most that many"
        )
    # One seeded ranking over all eligible items (categories are not balanced here).
    flat = [
        Sample(s.id, s.images, s.question, s.options, s.answer, "all", s.source) for s in eligible
    ]
    chosen_ids = {s.id for s in seeded_subset(flat, size, seed, ["all"])}
    chosen = [s for s in eligible if s.id in chosen_ids]
    return TrainingSet(samples=chosen, excluded=len(train) - len(eligible), pool=len(train))


def write_rows(
    path: str | os.PathLike[str],
    samples: Sequence[Sample],
    scene_of: Callable[[Sample], str | None],
) -> list[dict[str, Any]]:
    """One JSONL row per sample: question, options, answer, images and its cached scene."""
    rows = [
        {
            "id": s.id,
            "question": s.question,
            "options": s.options,
            "answer": s.answer,
            "options_in_question": s.options_in_question,
            "category": s.category,
            "images": list(s.images),
            "scene": scene_of(s),
        }
        for s in samples
    ]
    atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in rows))
    return rows


def read_rows(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The training rows of ``path``, each checked: text ``id``, ``question`` and ``answer``,
    a non-empty list of image paths, and a ``scene`` path (``null`` until built)."""
    path = Path(path)
    if not path.is_file():
        raise InvalidInputError(f"{path}: no training data; run `think3d rl build-data` first")
    rows = read_jsonl(path)
    for number, row in enumerate(rows, start=1):
        problems = [
            key for key in ("id", "question", "answer") if not isinstance(row.get(key), str)
        ]
        images = row.get("images")
        if not (isinstance(images, list) and images and all(isinstance(i, str) for i in images)):
            problems.append("images")
        if row.get("scene") is not None and not isinstance(row["scene"], str):
            problems.append("scene")
        if problems:
            raise InvalidInputError(
                f"{path}:{number}: field(s) {', '.join(problems)} missing or of the wrong type "
                "(rebuild the file with `think3d rl build-data`)"
            )
    return rows


def missing_scenes(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Ids of rows whose precomputed scene file is absent (reported before training)."""
    return [row["id"] for row in rows if not row.get("scene") or not Path(row["scene"]).is_file()]


@dataclass(frozen=True)
class BuiltData:
    """What :func:`build_data` wrote: the rows, the training set, and the ids of the rows whose
    scene is not cached yet (another shard's, or ``reconstruct=False``)."""

    rows: list[dict[str, Any]]
    training: TrainingSet
    missing: list[str]


def build_data(
    out: str | os.PathLike[str],
    reconstructor: Reconstructor,
    *,
    data_dir: str | os.PathLike[str] | None = None,
    size: int = 977,
    seed: int = 0,
    reconstruct: bool = True,
    shard: tuple[int, int] = (0, 1),
    on_item: Callable[[], None] | None = None,
) -> BuiltData:
    """What ``think3d rl build-data`` does: sample ``size`` MindCube training items without any
    tinybench scene (counted settings or not), write ``train_ids.json`` and ``train.jsonl`` into
    ``out``, and reconstruct this shard's scenes into the shared cache (``shard`` = (i, n):
    every n-th item from i, so that n processes or GPUs split the work).

    Every row names its scene's cache path, reconstructed by this shard or not, so that the
    shards' rows agree; ``on_item`` is called after each item (progress bars).
    """
    from think3d.bench.datasets import load_mindcube_table
    from think3d.images import load_images
    from think3d.recon.api import reconstruct as reconstruct_scene
    from think3d.recon.api import reconstruction_key
    from think3d.recon.base import ReconstructionSettings
    from think3d.recon.cache import SceneCache

    index, count = shard
    folder = Path(out)
    train_items = load_mindcube_table("MindCube_train.jsonl", data_dir)
    # Every tinybench scene is held out, counted settings or not.
    evaluation = load_mindcube_table("MindCube_tinybench.jsonl", data_dir, counted_only=False)
    chosen = build_training_set(train_items, evaluation, size=size, seed=seed)
    write_ids(
        folder / "train_ids.json",
        chosen.samples,
        seed=seed,
        description=f"MindCube_train items without tinybench scenes ({chosen.excluded} "
        f"of {chosen.pool} excluded)",
    )
    cache = SceneCache()
    settings = ReconstructionSettings()
    mine = {s.id for s in chosen.samples[index::count]}
    paths: dict[str, str] = {}
    for sample in chosen.samples:
        images = load_images(list(sample.images))
        key = reconstruction_key(images, reconstructor, settings)
        if reconstruct and sample.id in mine and cache.get(key) is None:
            reconstruct_scene(images, reconstructor, settings=settings, cache=cache)
        paths[sample.id] = str(cache.path(key))
        if on_item is not None:
            on_item()
    rows = write_rows(folder / "train.jsonl", chosen.samples, lambda s: paths[s.id])
    return BuiltData(rows, chosen, missing_scenes(rows))
