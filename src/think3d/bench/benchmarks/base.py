"""What a benchmark is: one :class:`Benchmark` record, everything about it in one place.

Its hub repository and the files to fetch, its subsets, its loader (the upstream files →
:class:`~think3d.bench.samples.Sample`), how its answers are read (the official reader), its
report columns and how they aggregate, and how a harness's or a file's lines map onto its
categories. The registry (:data:`think3d.bench.benchmarks.BENCHMARK_RECORDS`) holds one per
benchmark; the CLI's choices, loading, scoring, ``score`` and ``report`` read it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from think3d.answers import OfficialReader
from think3d.bench.samples import Sample

__all__ = ["Aggregate", "Benchmark", "Loader"]

Loader = Callable[[Path, Path, str], list[Sample]]
"""``(data folder, work folder, subset) → samples``: a benchmark's upstream files read."""

Aggregate = Callable[[dict[str, float], Mapping[str, Sequence[float]]], None]
"""Adds a benchmark's derived columns (an overall, a task made of levels) to one run's
per-column accuracy, given each column's scores."""


def _no_derived_columns(accuracy: dict[str, float], scores: Mapping[str, Sequence[float]]) -> None:
    return None


@dataclass(frozen=True)
class Benchmark:
    """One benchmark.

    Args:
        name: its name on the command line and in results (``mindcube``).
        hub_repo: its Hugging Face dataset repository.
        hub_files: the files of that repository it reads (``allow_patterns``).
        subsets: the ``--subset`` values it accepts.
        scoring_subset: the subset with every item's answer (``score`` reads answers there).
        load: its loader.
        reader: how its official code reads an answer.
        columns: its report columns, the official layout (the overall last).
        column_of: category → column, where they differ (MindCube's ``among`` → ``Among``).
        aggregate: adds the derived columns to a run's accuracy.
        derived_counts: derived column → the columns whose items it counts (none: every
            item, as a pooled overall).
        one_category: the category of every item, for a benchmark with one column (a
            harness may call it anything).
        category_of_id: a category read from an item's id, when the data set is not at hand.
        retired_subsets: subsets of earlier releases → the error saying what replaced them.
        video_frames: its images are frames of one video, in order (the prompt says so).
        always_b_chance: its chance row is always answering (B), not a uniform guess.
        beside: another benchmark whose table it shows beside its own, as column
            ``(name, its column, our column)`` (the paper's Table 2: BLINK MV beside VSI).
        table_order: where its table stands in a report (the paper's order).
        notes: lines the report adds under a run that reproduces one of its paper rows.
    """

    name: str
    hub_repo: str
    hub_files: tuple[str, ...]
    subsets: tuple[str, ...]
    scoring_subset: str
    load: Loader
    reader: OfficialReader
    columns: tuple[str, ...]
    column_of: Mapping[str, str] = field(default_factory=dict)
    aggregate: Aggregate = _no_derived_columns
    derived_counts: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    one_category: str | None = None
    category_of_id: Callable[[str], str | None] | None = None
    retired_subsets: Mapping[str, str] = field(default_factory=dict)
    video_frames: bool = False
    always_b_chance: bool = False
    beside: tuple[str, str, str] | None = None
    table_order: int = 0
    notes: tuple[str, ...] = ()

    def column(self, category: str) -> str:
        """The report column of a category."""
        return self.column_of.get(category, category)
