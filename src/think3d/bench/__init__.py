"""Benchmarks: loaders, scoring, resumable evaluation and paper-style reports."""

from think3d.bench.datasets import BENCHMARKS, load_benchmark, parse_inline_options
from think3d.bench.evaluate import EvalOutcome, EvalSettings, evaluate, rescore
from think3d.bench.results import ResultRow, read_results
from think3d.bench.samples import Sample, seeded_subset
from think3d.bench.scoring import mean_relative_accuracy, score_answer


def __getattr__(name: str) -> object:
    if name == "extract_answer":  # deprecated; it warns when called
        from think3d.bench import scoring

        return scoring.extract_answer
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "BENCHMARKS",
    "EvalOutcome",
    "EvalSettings",
    "ResultRow",
    "Sample",
    "evaluate",
    "load_benchmark",
    "mean_relative_accuracy",
    "parse_inline_options",
    "read_results",
    "rescore",
    "score_answer",
    "seeded_subset",
]
