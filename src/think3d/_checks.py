"""Shape and value checks used at the public boundary (private kernels trust their input)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TypeGuard

import numpy as np

from think3d.errors import InvalidInputError
from think3d.limits import MAX_RECORD_NUMBER

Dim = int | str


def check_array(
    name: str,
    value: object,
    shape: Sequence[Dim],
    *,
    dims: dict[str, int] | None = None,
    finite: bool = True,
    error: type[InvalidInputError] = InvalidInputError,
) -> np.ndarray:
    """Return ``value`` as an array after checking its shape and (optionally) finiteness.

    Args:
        name: the argument or field name used in the error message.
        value: anything ``np.asarray`` accepts.
        shape: expected shape; an ``int`` must match exactly, a ``str`` names a dimension whose
            size is bound on first sight and must agree across calls that share ``dims``.
        dims: named dimension sizes seen so far; updated in place.
        finite: reject NaN and infinity (floating arrays only).
        error: the exception type to raise (a subclass of :class:`InvalidInputError`).

    Raises:
        InvalidInputError: naming ``name``, the expected and the actual shape.
    """
    array = np.asarray(value)

    def wrong_shape() -> InvalidInputError:
        expected = "(" + ", ".join(str(d) for d in shape) + ")"
        return error(f"{name}: expected shape {expected}, got {tuple(array.shape)}")

    if array.ndim != len(shape):
        raise wrong_shape()
    bound = dims if dims is not None else {}
    for axis, (want, got) in enumerate(zip(shape, array.shape, strict=True)):
        if isinstance(want, int):
            if want != got:
                raise wrong_shape()
            continue
        if want in bound and bound[want] != got:
            raise error(
                f"{name}: dimension {axis} ({want}) is {got}, but {want}={bound[want]} elsewhere"
            )
        bound[want] = got
    if finite and array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        bad = int(np.count_nonzero(~np.isfinite(array)))
        raise error(f"{name}: {bad} value(s) are NaN or infinite")
    return array


def is_number(value: object) -> TypeGuard[int | float]:
    """A finite JSON number of a sane size: ``bool`` is an int to Python but not a number to a
    record, NaN or infinity would poison every mean taken over it, and a 400-digit integer
    overflows the first float it meets (:data:`~think3d.limits.MAX_RECORD_NUMBER`)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    # Compared before any float conversion: math.isfinite(10**400) raises OverflowError.
    return abs(value) <= MAX_RECORD_NUMBER and (isinstance(value, int) or math.isfinite(value))


LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
"""The addresses a server may bind without a token: this machine's loopback names, exactly
(``think3d mcp --http`` and ``think3d view`` alike; another 127.x address needs a token too,
as a rule that is simple to state and to check)."""


def is_loopback(host: str) -> bool:
    """Whether binding ``host`` needs no token (:data:`LOOPBACK_HOSTS`)."""
    return host in LOOPBACK_HOSTS
