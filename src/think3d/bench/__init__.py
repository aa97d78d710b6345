"""Benchmarks: loaders, scoring, resumable evaluation and paper-style reports."""

from think3d.bench.datasets import BENCHMARKS, load_benchmark, parse_inline_options
from think3d.bench.samples import Sample, seeded_subset
from think3d.bench.scoring import mean_relative_accuracy, score_answer

__all__ = [
    "BENCHMARKS",
    "Sample",
    "load_benchmark",
    "mean_relative_accuracy",
    "parse_inline_options",
    "score_answer",
    "seeded_subset",
]
