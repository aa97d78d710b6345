"""Explicit thread counts.

On small shared machines a multi-threaded BLAS can be 100x slower when another core is busy,
so think3d's command line runs everything on one thread unless told otherwise
(``--threads`` or ``THINK3D_THREADS``). The render kernels are serial by design.
"""

from __future__ import annotations

import os
import sys

from think3d.errors import InvalidInputError

__all__ = ["current_threads", "default_threads", "limit_threads"]

_limiter: object = None  # the threadpoolctl limiter in force (kept alive)
_current: int | None = None


def default_threads() -> int:
    """``THINK3D_THREADS`` if set, else 1."""
    value = os.environ.get("THINK3D_THREADS", "1")
    threads = int(value) if value.strip().isdigit() else 0
    if threads < 1:
        raise InvalidInputError(f"THINK3D_THREADS: expected a positive integer, got {value!r}")
    return threads


def limit_threads(threads: int) -> None:
    """Use ``threads`` threads in BLAS/OpenMP (through threadpoolctl), numba and, when it is
    loaded, PyTorch."""
    global _limiter, _current
    if threads < 1:
        raise InvalidInputError(f"threads: expected a positive integer, got {threads}")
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
