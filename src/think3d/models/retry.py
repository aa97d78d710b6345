"""One retry layer: exponential backoff with jitter, ``Retry-After`` honoured."""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["RetryPolicy", "retry_delay"]


@dataclass(frozen=True)
class RetryPolicy:
    """How transient failures (HTTP 429, 5xx, connection errors, timeouts) are retried.

    Args:
        max_attempts: total attempts, the first included.
        base_delay: seconds before the first retry; doubled each time.
        max_delay: cap on one wait (also caps ``Retry-After``).
        jitter: each wait is multiplied by a random factor in ``[1, 1 + jitter]``.
    """

    max_attempts: int = 5
    base_delay: float = 1.0
    max_delay: float = 60.0
    jitter: float = 0.25


def retry_delay(
    policy: RetryPolicy,
    attempt: int,
    retry_after: float | None,
    rng: Callable[[], float] = random.random,
) -> float:
    """Seconds to wait before attempt ``attempt + 1`` (``attempt`` counts from 1).

    The server's ``Retry-After`` wins when given (and finite) (it knows its own limits); otherwise
    ``base_delay * 2**(attempt - 1)`` with jitter, capped at ``max_delay``.
    """
    if retry_after is not None and math.isfinite(retry_after):
        return min(max(retry_after, 0.0), policy.max_delay)
    delay = policy.base_delay * 2 ** (attempt - 1)
    return min(delay * (1 + policy.jitter * rng()), policy.max_delay)
