"""The renderer's pixel keys, shared by the kernels and their callers without importing numba.

A key is ``(float32 bits of depth) << 32 | point index``: depths are positive, so their bit
patterns order like the numbers, and the smallest key is the nearest point, ties going to the
lower index.
"""

from __future__ import annotations

import numpy as np

EMPTY_KEY = np.int64(np.iinfo(np.int64).max)
INDEX_MASK = np.int64(0xFFFFFFFF)
