"""Eq 24's terms scaled to a loop's errors: the stated shares at e = 0, the median and e95."""

from __future__ import annotations

import numpy as np
import pytest

from magcarrier.control.tau_scaling import TauScaling
from magcarrier.validation import ParameterError

GAINS = {"kp": 1.5, "ki": 4.0, "kd": 0.05}


def test_the_terms_add_the_share_at_e95_and_less_below():
    errors = np.random.default_rng(0).normal(0, 20e-6, (200, 3, 2))
    sc = TauScaling.of_errors(errors, GAINS, x=2.0)
    assert sc.e95 == pytest.approx(np.percentile(np.abs(errors), 95))
    assert sc.w * sc.e95 == pytest.approx(2.0)
    t = sc.terms(0.5)
    for i, k in (("1", "kp"), ("2", "ki"), ("3", "kd")):
        assert t[f"w{i}"] == sc.w
        assert t[f"v{i}"] * np.cosh(sc.w * sc.e95) / GAINS[k] == pytest.approx(0.5)
    s = sc.summary(0.5)
    assert s["share_at_0"] == pytest.approx(0.5 / np.cosh(2.0))
    assert s["share_at_0"] < s["share_at_median"] < s["share_at_e95"] == 0.5
    assert s["e95_um"] == pytest.approx(sc.e95 * 1e6) and set(s["v_loop"]) == {"v1", "v2", "v3"}


@pytest.mark.parametrize(
    "kw, name", [({"e95": 0.0}, "e95"), ({"x": -1.0}, "x"), ({"gains": (1.0, 2.0)}, "gains")]
)
def test_bad_scaling_raises(kw, name):
    base = {"e95": 1e-5, "median": 5e-6, "x": 2.0, "gains": (1.0, 1.0, 1.0)}
    with pytest.raises(ParameterError, match=name):
        TauScaling(**{**base, **kw})
