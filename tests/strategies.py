"""Shared hypothesis strategies and the example budget of the property tests.

CI runs each property on a fixed seed with a modest budget; ``THINK3D_FUZZ_EXAMPLES=400``
(for example) runs a longer campaign with the same tests.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

EXAMPLES = int(os.environ.get("THINK3D_FUZZ_EXAMPLES", "40"))


def fuzz(scale: int = 1) -> settings:
    """The settings of one property test: ``scale`` × the budget, derandomized, no deadline."""
    return settings(
        max_examples=EXAMPLES * scale,
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )


def json_values(max_leaves: int = 20) -> st.SearchStrategy:
    """Any JSON value: scalars (huge integers, NaN and infinities included), lists, objects."""
    return st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
        lambda children: (
            st.lists(children, max_size=4)
            | st.dictionaries(st.text(max_size=10), children, max_size=4)
        ),
        max_leaves=max_leaves,
    )


JSON_VALUES = json_values()
"""The default :func:`json_values` strategy."""
