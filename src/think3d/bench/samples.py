"""The one sample type of every benchmark, and seeded, reproducible subsets."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from think3d._io import atomic_write_json
from think3d._json import read_json
from think3d.errors import InvalidInputError
from think3d.limits import plain_json, plain_text

__all__ = ["Sample", "read_ids", "seeded_subset", "write_ids"]


@dataclass(frozen=True, eq=False)
class Sample:
    """One benchmark question.

    Args:
        id: the upstream item id (``among_group1_q1``, ``val_Multi-view_Reasoning_1``, ...).
        images: file paths of the input images or sampled frames, camera order.
        question: the question as the model should see it (options may be inline).
        options: letter → option text (empty when only inline).
        answer: the ground-truth letter (or number, for numeric VSI questions).
        category: the reporting category (``among``, ``Rel. Dir.``, ...).
        source: the benchmark name, and upstream fields worth keeping.
        frames: for video benchmarks, a callable that samples frames on demand (images are
            then empty until :meth:`load_images`).
        options_in_question: the question text already lists the options (MindCube, BLINK),
            so prompts do not list them again.
    """

    id: str
    images: tuple[str, ...]
    question: str
    options: dict[str, str]
    answer: str
    category: str
    source: dict[str, Any] = field(default_factory=dict)
    frames: Callable[[], list[Any]] | None = None
    options_in_question: bool = False

    def __post_init__(self) -> None:
        # Where a benchmark's text enters evaluation: lone surrogates become U+FFFD once, so
        # that the id a result line records is the id the next run looks for (resume).
        for name in ("id", "question", "answer", "category"):
            value = getattr(self, name)
            if isinstance(value, str):
                object.__setattr__(self, name, plain_text(value))
        if isinstance(self.options, dict):
            object.__setattr__(self, "options", plain_json(self.options))

    @property
    def benchmark(self) -> str:
        return str(self.source.get("benchmark", ""))

    def load_images(self) -> list[Any]:
        """The inputs as RGB arrays: the image files, or the sampled video frames."""
        if self.frames is not None:
            return self.frames()
        from think3d.images import load_images

        return load_images(list(self.images))


def seeded_subset(
    samples: Sequence[Sample], per_category: int, seed: int, categories: Sequence[str] | None = None
) -> list[Sample]:
    """``per_category`` samples of each category, chosen by a seeded hash of their ids.

    The choice depends only on the seed and the ids (not on file order or Python's hash
    seed), so anyone with the same data gets the same subset; the ids are also committed.
    """
    chosen: list[Sample] = []
    wanted = categories or sorted({s.category for s in samples})
    for category in wanted:
        pool = [s for s in samples if s.category == category]
        if len(pool) < per_category:
            raise InvalidInputError(
                f"subset: category {category!r} has {len(pool)} samples, fewer than {per_category}"
            )
        # Ranking by a hash of (seed, id), not random.sample: adding or reordering items in the
        # data set never changes which of the old items are chosen.
        ranked = sorted(pool, key=lambda s: hashlib.sha256(f"{seed}:{s.id}".encode()).hexdigest())
        chosen += sorted(ranked[:per_category], key=lambda s: s.id)  # stable order for files
    return chosen


def write_ids(
    path: str | os.PathLike[str], samples: Sequence[Sample], *, seed: int, description: str
) -> Path:
    """Save a subset's ids (with how they were chosen) as JSON."""
    document = {"description": description, "seed": seed, "ids": [sample.id for sample in samples]}
    atomic_write_json(path, document, indent=1)
    return Path(path)


def read_ids(path: str | os.PathLike[str]) -> list[str]:
    ids = read_json(path, "id list").get("ids")
    if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
        raise InvalidInputError(f"{path}: 'ids' must be a list of sample ids")
    return ids
