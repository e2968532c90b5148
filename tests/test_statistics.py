"""The shared statistics: relative paired changes, their verdict, and the share of an
oracle's change (paired bootstrap)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier.analysis.statistics import (
    UNRESOLVED,
    change_verdict,
    paired_change,
    rel_change,
    share_of_oracle,
)


def test_rel_change_is_per_pair_percent():
    a, b = np.array([2.0, 4.0]), np.array([1.0, 5.0])
    np.testing.assert_array_equal(rel_change(a, b), [-50.0, 25.0])


def test_change_verdict_needs_an_interval_that_excludes_zero():
    assert change_verdict(-3.0, -1.0) == "lowers"
    assert change_verdict(1.0, 3.0) == "raises"
    assert change_verdict(-1.0, 1.0) == UNRESOLVED
    assert change_verdict(float("nan"), float("nan")) == UNRESOLVED


def test_paired_change_matches_scipy_paired_t_interval():
    from scipy import stats

    rng = np.random.default_rng(3)
    a = rng.uniform(1.0, 2.0, 12)
    b = a * rng.normal(0.9, 0.05, 12)
    d = (b - a) / a * 100
    ci = stats.ttest_1samp(d, 0.0).confidence_interval(0.95)
    m, lo, hi = paired_change(a, b)
    assert (
        m == pytest.approx(d.mean())
        and lo == pytest.approx(ci.low)
        and hi == pytest.approx(ci.high)
    )
    m1, lo1, hi1 = paired_change(a[:1], b[:1])
    assert m1 == pytest.approx(d[0]) and np.isnan(lo1) and np.isnan(hi1)


def test_share_of_oracle_against_a_direct_bootstrap():
    """The point is the ratio of mean changes; the interval holds it and agrees with a
    paired percentile bootstrap written out (BCa differs from it by a skew correction)."""
    rng = np.random.default_rng(5)
    unc = rng.uniform(1.0, 2.0, 20)
    d = {"uncalibrated": unc, "calibrated": unc * 0.8 + rng.normal(0, 0.01, 20),
         "oracle": unc * 0.6 + rng.normal(0, 0.01, 20)}  # fmt: skip
    share, lo, hi = share_of_oracle(d)
    assert share == pytest.approx(
        (unc.mean() - d["calibrated"].mean()) / (unc.mean() - d["oracle"].mean())
    )
    assert lo < share < hi and share == pytest.approx(0.5, abs=0.05)
    idx = rng.integers(0, 20, (4000, 20))
    u, c, o = (d[a][idx] for a in ("uncalibrated", "calibrated", "oracle"))
    boot = (u.mean(1) - c.mean(1)) / (u.mean(1) - o.mean(1))
    p_lo, p_hi = np.percentile(boot, [2.5, 97.5])
    width = hi - lo
    assert abs(lo - p_lo) < 0.25 * width and abs(hi - p_hi) < 0.25 * width
    # unpaired resampling would give a far wider interval: the arms' seed-to-seed spread
    # (unc uniform in 1-2) cancels only in pairs
    assert width < 0.1
    assert share_of_oracle(d) == (share, lo, hi)  # a fixed seed: the same interval
    with pytest.raises(ValueError, match="seeds"):
        share_of_oracle({**d, "oracle": d["oracle"][:5]})
    with pytest.raises(ValueError, match="seeds"):
        share_of_oracle({a: v[:1] for a, v in d.items()})
    with pytest.raises(ValueError, match="arms"):
        share_of_oracle({"uncalibrated": unc, "calibrated": unc})
    with pytest.raises(ValueError, match=r"oracle'.*finite values"):
        share_of_oracle({**d, "oracle": np.r_[np.nan, d["oracle"][1:]]})
    with pytest.raises(ValueError, match="oracle mean different"):
        share_of_oracle({**d, "oracle": unc.copy()})  # the same mean: no change


@given(
    st.floats(min_value=-1e6, max_value=1e6, allow_nan=False),
    st.integers(min_value=2, max_value=30),
)
def test_zero_spread_is_true_for_equal_values_and_false_once_one_differs(x, n):
    from magcarrier.analysis.statistics import zero_spread

    assert zero_spread([x] * n)
    assert zero_spread([x] * n + [np.nan, np.inf])  # non-finite values are ignored
    assert not zero_spread([x] * (n - 1) + [x + 1e-3 * max(1.0, abs(x))])
    assert not zero_spread([x]) and not zero_spread([x, np.nan])  # no interval at all
