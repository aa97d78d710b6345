"""The benchmarks, one record and one module each: MindCube, BLINK Multi-view and VSI-Bench.

:data:`BENCHMARK_RECORDS` is the registry (as the reconstruction backends have theirs); the
CLI's choices, loading, scoring, ``score`` and ``report`` read it. Adding a benchmark is one
module here (its loader and its :class:`~think3d.bench.benchmarks.base.Benchmark` record) and
one line below (``docs/architecture.md`` has the recipe).
"""

from think3d.answers import register_reader
from think3d.bench.benchmarks.base import Benchmark
from think3d.bench.benchmarks.blink import BLINK
from think3d.bench.benchmarks.mindcube import MINDCUBE
from think3d.bench.benchmarks.vsibench import VSIBENCH
from think3d.errors import InvalidInputError

__all__ = ["BENCHMARK_RECORDS", "Benchmark", "benchmark_record"]

BENCHMARK_RECORDS: dict[str, Benchmark] = {
    record.name: record
    for record in (
        MINDCUBE,
        BLINK,
        VSIBENCH,
    )
}
"""Every benchmark by name, in the order the CLI lists them."""

for _record in BENCHMARK_RECORDS.values():
    # Episodes and scores read a benchmark's answers by its name (think3d.answers).
    register_reader(_record.name, _record.reader)


def benchmark_record(name: str) -> Benchmark:
    """A benchmark's record by name.

    Raises:
        InvalidInputError: no benchmark has that name (the message lists them).
    """
    record = BENCHMARK_RECORDS.get(name) if isinstance(name, str) else None
    if record is None:
        raise InvalidInputError(
            f"benchmark: {name!r} is unknown; use one of {', '.join(BENCHMARK_RECORDS)}"
        )
    return record
