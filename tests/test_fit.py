"""Eq 9 cubic fit and the paper's constants."""

from __future__ import annotations

import numpy as np
import pytest

from magcarrier import paper
from magcarrier.physics.coil import Coil
from magcarrier.physics.eq9_fit import FitRange, axial_db2_dx, fit_cubic, fit_eq9
from magcarrier.validation import ParameterError


def test_fit_recovers_an_exact_cubic():
    x = np.linspace(0.0, 0.03, 50)
    c = np.array([-3.0e7, 2.0e6, -4.0e4, 300.0])
    fit = fit_cubic(x, np.polyval(c, x))
    np.testing.assert_allclose(fit.coeffs_si, c, rtol=1e-8)
    assert fit.r2 == pytest.approx(1.0, abs=1e-12)
    assert np.abs(fit.residuals).max() < 1e-9


def test_paper_unit_conversion_round_trips():
    x = np.linspace(0.0, 0.03, 50)
    y = np.array([paper.eq9_paper(v) for v in x])
    fit = fit_cubic(x, y)
    np.testing.assert_allclose(fit.coeffs_paper_units, paper.EQ9_COEFFS_PAPER, rtol=1e-8)
    assert paper.eq9_paper(15e-3) == pytest.approx(23.21875)


def test_samples_are_the_derivative_of_eq8():
    coil = Coil()
    x = np.array([2e-3, 15e-3, 28e-3])
    h = 1e-7
    fd = -(coil.axial_field(x + h, 1.0) ** 2 - coil.axial_field(x - h, 1.0) ** 2) / (2 * h)
    np.testing.assert_allclose(axial_db2_dx(coil, x), fd, rtol=1e-6)


def test_eq9_fit_is_good_and_about_a_quarter_below_the_paper():
    fit = fit_eq9()
    assert fit.r2 > 0.99
    ratio = np.asarray(paper.EQ9_COEFFS_PAPER) / fit.coeffs_paper_units
    assert np.all((ratio > 1.1) & (ratio < 1.35))  # same shape, paper ≈ 1.2× ours


def test_b_constant_si_is_the_model_at_15_mm():
    assert float(axial_db2_dx(Coil(), np.array([paper.B_DISTANCE]))[0]) == pytest.approx(
        paper.B_CONSTANT_SI, rel=1e-9
    )
    assert paper.b_constant() == paper.B_CONSTANT_SI
    assert paper.b_constant("paper") == pytest.approx(28.0)
    with pytest.raises(ParameterError, match="kind"):
        paper.b_constant("cgs")


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"start": -1e-3}, "start"),
        ({"stop": 0.0}, "stop"),
        ({"start": 0.02, "stop": 0.01}, "stop"),
        ({"samples": 3}, "samples"),
        ({"samples": 10.5}, "samples"),
    ],
)
def test_bad_fit_range_raises(kwargs, name):
    with pytest.raises(ParameterError) as err:
        FitRange(**kwargs)
    assert err.value.name == name


def test_bad_samples_raise():
    with pytest.raises(ParameterError, match="x"):
        fit_cubic(np.zeros(3), np.zeros(3))
    with pytest.raises(ParameterError, match="y"):
        fit_cubic(np.linspace(0, 1, 5), np.array([0, 1, np.nan, 2, 3]))
