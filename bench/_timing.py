"""Timing helper shared by the benchmark scripts."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_ms(function: Callable[[], object], repeats: int = 9) -> float:
    """Median wall time of ``function`` in milliseconds, after one warm-up call."""
    function()
    samples = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        samples.append((time.perf_counter() - started) * 1000)
    return statistics.median(samples)


NETWORKS = ("pi3", "da3-small", "da3-base")
"""The networks the benches build at full size with random weights."""


def network_list(text: str) -> list[str]:
    """A comma-separated ``--backends``/``--models`` value, each one of :data:`NETWORKS`
    (an ``argparse`` type: a wrong name is a usage error that lists the accepted ones)."""
    import argparse

    names = [name.strip() for name in text.split(",") if name.strip()]
    wrong = [name for name in names if name not in NETWORKS]
    if wrong or not names:
        raise argparse.ArgumentTypeError(
            f"{', '.join(map(repr, wrong)) or 'nothing'}: use one or more of "
            f"{', '.join(NETWORKS)}, comma-separated"
        )
    return names


def spread(samples: list[float]) -> str:
    """``median (min–max, n)`` of a list of seconds, as the benches print repeated timings."""
    ordered = sorted(samples)
    median = statistics.median(ordered)
    return f"{median:.2f} ({ordered[0]:.2f}–{ordered[-1]:.2f}, n={len(ordered)})"
