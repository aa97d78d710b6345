"""Explicit thread counts.

On small shared machines a multi-threaded BLAS can be 100x slower when another core is busy,
so think3d's command line runs everything on one thread unless told otherwise
(``--threads`` or ``THINK3D_THREADS``). The render kernels are serial by design.
"""

from __future__ import annotations

import os
import sys

from think3d.errors import InvalidInputError
from think3d.limits import echo

__all__ = ["check_threads", "current_threads", "default_threads", "limit_threads", "max_threads"]

_limiter: object = None  # the threadpoolctl limiter in force (kept alive)
_current: int | None = None


def max_threads() -> int:
    """The most threads a count may ask for: the CPUs this process may use (a billion threads
    would only exhaust memory: COLMAP ended in ``std::bad_alloc``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def default_threads() -> int:
    """``THINK3D_THREADS`` if set, else 1."""
    value = os.environ.get("THINK3D_THREADS", "1")
    text = value.strip()
    # ASCII digits only: "²".isdigit() is true and int("²") raises.
    threads = int(text) if text.isascii() and text.isdigit() and len(text) <= 9 else 0
    if threads < 1:
        raise InvalidInputError(f"THINK3D_THREADS: expected a positive integer, got {echo(value)}")
    return check_threads(threads, "THINK3D_THREADS")


def check_threads(threads: int, what: str = "threads") -> int:
    """``threads`` if it is a count from 1 to :func:`max_threads`.

    Raises:
        InvalidInputError: otherwise, naming ``what`` and the CPU count.
    """
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise InvalidInputError(f"{what}: expected a positive integer, got {echo(threads)}")
    if threads > max_threads():
        raise InvalidInputError(
            f"{what}: {threads} threads, but this machine gives this process "
            f"{max_threads()} CPUs; use at most {max_threads()}"
        )
    return threads


def limit_threads(threads: int) -> None:
    """Use ``threads`` threads in BLAS/OpenMP (through threadpoolctl), numba and, when it is
    loaded, PyTorch."""
    global _limiter, _current
    check_threads(threads)
    from threadpoolctl import threadpool_limits  # 3 ms: not at import (renders never need it)

    _limiter = threadpool_limits(limits=threads)
    numba = sys.modules.get("numba")
    if numba is not None:
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    else:  # not imported yet (`think3d --help` never does): its pool starts at this size
        os.environ.setdefault("NUMBA_NUM_THREADS", str(threads))
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)
    _current = threads


def current_threads() -> int:
    """The count set by :func:`limit_threads`, else :func:`default_threads`."""
    return _current if _current is not None else default_threads()
