"""Printed intervals: bounds that differ print differently; equal bounds say so."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from magcarrier.reporting.numbers import distinct_digits, span_text

finite = st.floats(min_value=-1e9, max_value=1e9, allow_nan=False, allow_infinity=False)


@given(finite, finite, st.integers(min_value=1, max_value=6))
def test_distinct_bounds_never_print_alike(a, b, digits):
    lo, hi = min(a, b), max(a, b)
    text = span_text(lo, hi, digits)
    if lo == hi:
        assert text.endswith("an interval of zero width")
    else:
        left, right = text.split("–")
        assert left != right
        # the printed bounds are the bounds, rounded (to at least `digits` digits)
        assert math.isclose(float(left), lo, rel_tol=10 ** (1 - digits), abs_tol=1e-300)
        assert math.isclose(float(right), hi, rel_tol=10 ** (1 - digits), abs_tol=1e-300)


def test_digits_grow_only_as_far_as_needed():
    assert distinct_digits([1.0, 2.0], 2) == 2
    assert distinct_digits([1.891, 1.897], 2) == 3  # 1.89 and 1.9
    assert distinct_digits([3.0, 3.0], 2) == 2  # equal values may print the same
    assert span_text(0.9388, 0.9398, 2, sep=" to ") == "0.939 to 0.94"
