"""The compiled edge reading (``magcarrier.vision._edges``) against closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import ndtr

from magcarrier.vision import _edges as ed


@given(st.floats(0.5, 14.0), st.floats(-3, 3), st.integers(0, 20))
@settings(max_examples=50)
def test_crossing_is_the_linear_interpolation_of_the_first_sign_change(
    r_c: float, slope_sign: float, i0: int
) -> None:
    rr = np.linspace(0.0, 15.0, 61)
    prof = np.tanh(rr - r_c) * (1.0 if slope_sign >= 0 else -1.0)
    got = ed.crossing(rr, prof, 0.0, i0)
    if rr[i0] >= r_c or np.isclose(prof[i0], 0.0):
        return  # starts beyond the change: no crossing ahead (or on it)
    k = int(np.argmax(np.sign(prof[i0:]) != np.sign(prof[i0]))) + i0
    pair = np.array([prof[k - 1], prof[k]]), np.array([rr[k - 1], rr[k]])
    order = np.argsort(pair[0])  # np.interp needs increasing abscissae
    ref = np.interp(0.0, pair[0][order], pair[1][order])
    assert got == pytest.approx(ref, abs=1e-12)
    assert np.isnan(ed.crossing(rr, np.ones(61), 0.0, 0))
    assert np.isnan(ed.crossing(rr, prof, 0.0, 60))


@pytest.mark.parametrize("polarity", [-1.0, 1.0])
@pytest.mark.parametrize("radius", [5.0, 7.3, 11.8])
@pytest.mark.parametrize("blur", [0.4, 0.8, 1.2])
def test_a_blurred_disk_gives_its_edge(polarity: float, radius: float, blur: float) -> None:
    """An erf edge's integral is exactly its centre: the radius to the bin quadrature."""
    rr = np.arange(0.125, radius + 4.5, 0.25)
    prof = polarity * 60.0 * ndtr(-(rr - radius) / blur)
    n = np.maximum(np.round(2 * np.pi * rr / 0.25 * 0.25), 1.0)
    wt = np.sqrt(n) / 3.0
    ok, r, contrast, kind, b_sign, lo, hi = ed.edge_radius(rr, prof, wt, n, radius, ed.AUTO)
    assert ok and kind == ed.DISK
    assert r == pytest.approx(radius, abs=0.01)
    assert contrast == pytest.approx(polarity * 60.0, rel=1e-3)
    assert (b_sign, lo, hi) == (0.0, 0.0, 0.0)


def test_a_sharp_dark_ring_around_a_bright_core_is_measured_at_its_outer_edge() -> None:
    rr = np.arange(0.125, 15.0, 0.25)
    prof = np.where(rr < 7.0, 40.0, np.where(rr < 9.0, -50.0, 0.0))
    n = np.maximum(np.round(2 * np.pi * rr), 1.0)
    ok, r, contrast, kind, b_sign, lo, hi = ed.edge_radius(
        rr, prof, np.sqrt(n) / 3, n, 9.0, ed.AUTO
    )
    assert ok and kind == ed.RING and contrast == pytest.approx(40.0)
    assert r == pytest.approx(9.0, abs=0.15)
    assert b_sign == -1.0 and lo == pytest.approx(7.0, abs=0.15) and hi == pytest.approx(r + 1.0)


def test_a_flat_profile_has_no_edge() -> None:
    rr = np.arange(0.125, 15.0, 0.25)
    n = np.ones(rr.size)
    assert not ed.edge_radius(rr, np.full(rr.size, 30.0), n, n, 9.0, ed.DARK)[0]
