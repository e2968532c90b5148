"""The first-order lag analysis: response, fit, ISE and implied τ, start transient, speed law."""

import numpy as np
import pytest

from magcarrier.analysis.lag import (
    TAU_RANGE,
    fit_lag,
    implied_tau,
    lag_ise,
    lag_response,
    speed_exponent,
    start_transient,
)
from magcarrier.validation import ParameterError

T = np.arange(0.0, 20.0, 1 / 30)
RAMP = np.column_stack([40e-6 * T, -20e-6 * T])  # a reference moving one way on each axis


def test_lag_response_is_exact_on_a_ramp():
    # τ·dp/dt = r − p on r = v t from p(0) = 0: p = v (t − τ (1 − e^{−t/τ}))
    tau = 0.7
    p = lag_response(T, RAMP, RAMP[0], tau)
    want = np.outer(T - tau * (1 - np.exp(-T / tau)), [40e-6, -20e-6])
    np.testing.assert_allclose(p, want, rtol=0, atol=1e-15)
    with pytest.raises(ParameterError, match="tau"):
        lag_response(np.arange(3.0), np.zeros((3, 2)), np.zeros(2), 0.0)


@pytest.mark.parametrize("tau", [0.05, 0.8, 4.0])
def test_fit_lag_gives_back_the_lag(tau):
    pos = lag_response(T, RAMP, RAMP[0] + 2e-6, tau)
    fit = fit_lag(T, RAMP, pos)
    assert fit.tau == pytest.approx(tau, rel=1e-6)
    assert fit.explained == pytest.approx(1.0, abs=1e-9) and not fit.at_bound
    assert fit.tau_ci[0] <= fit.tau <= fit.tau_ci[1]
    assert fit.resid_rms < 1e-12


def test_implied_tau_inverts_the_lag_ise():
    tau = 1.3
    ise = lag_ise(T, RAMP, tau)
    assert ise.shape == (2,) and np.all(ise > 0)
    for k in (0, 1):
        assert implied_tau(T, RAMP, float(ise[k]), k) == pytest.approx(tau, rel=1e-5)
    # an ISE no τ in the range reaches: NaN, not a bound
    too_big = float(lag_ise(T, RAMP, TAU_RANGE[1])[0]) * 10
    assert np.isnan(implied_tau(T, RAMP, too_big, 0))


def test_start_transient_empty_for_a_lag_and_ends_after_a_kick():
    moving = np.ones(T.size, bool)
    moving[0] = False
    err = np.linalg.norm(RAMP - lag_response(T, RAMP, RAMP[0], 0.5), axis=1)
    assert start_transient(T, err, moving) == 0.0
    kicked = err + 200e-6 * np.exp(-T / 1.0)
    ts = start_transient(T, kicked, moving)
    assert 1.0 < ts < 10.0
    assert start_transient(T[:3], err[:3], moving[:3]) == 0.0  # too short to judge


def test_speed_exponent_of_a_power_law():
    v = np.array([35e-6, 44e-6, 58e-6])
    assert speed_exponent(v, 3.0 * v**2) == pytest.approx(2.0)
    assert speed_exponent(v, [1.0, np.nan, 2.0]) == pytest.approx(np.log(2) / np.log(58 / 35))
    assert speed_exponent([58e-6, 58e-6], [1.0, 2.0]) is None
