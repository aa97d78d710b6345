"""Loading a benchmark: its upstream files as published (JSONL, parquet, zip + mp4) from a
local folder: ``--data-dir``, else ``$THINK3D_DATA_DIR/<benchmark>``; when neither exists the
Hugging Face dataset repo is fetched through ``huggingface_hub`` (its cache; ``HF_HUB_OFFLINE``
respected), and otherwise it fails with what to download where. Each benchmark's own loader
is in its module (:mod:`think3d.bench.benchmarks`).
"""

from __future__ import annotations

import os
from pathlib import Path

from think3d.answers import parse_inline_options
from think3d.bench.benchmarks import BENCHMARK_RECORDS, benchmark_record
from think3d.bench.benchmarks.files import data_folder, default_work_dir
from think3d.bench.benchmarks.mindcube import load_mindcube_table, mindcube_setting
from think3d.bench.benchmarks.vsibench import VSI_TASKS
from think3d.bench.samples import Sample
from think3d.errors import InvalidInputError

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

BENCHMARKS = tuple(BENCHMARK_RECORDS)
HUB_REPOS = {name: record.hub_repo for name, record in BENCHMARK_RECORDS.items()}


def dataset_root(benchmark: str, data_dir: str | os.PathLike[str] | None = None) -> Path:
    """The folder holding a benchmark's upstream files (see the module docstring)."""
    return data_folder(benchmark_record(benchmark), data_dir)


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
    record = benchmark_record(benchmark)
    root = dataset_root(benchmark, data_dir)
    work = Path(work_dir) if work_dir else default_work_dir(benchmark)
    if subset in record.retired_subsets:
        raise InvalidInputError(record.retired_subsets[subset])
    if subset not in record.subsets:
        raise InvalidInputError(f"subset: {subset!r}; use one of {', '.join(record.subsets)}")
    return record.load(root, work, subset)
