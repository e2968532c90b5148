"""Kalman tracker: closed forms, coasting, gating, re-acquisition, smoothing, errors."""

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy.stats import chi2

from magcarrier.validation import ParameterError
from magcarrier.vision.tracker import Tracker, TrackerParams, smooth


def _line(n=60, dt=1 / 30, v=(40e-6, -25e-6), p0=(1e-4, 2e-4)):
    t = np.arange(n) * dt
    return t, np.asarray(p0) + np.outer(t, v)


def test_process_noise_is_the_piecewise_white_acceleration_closed_form():
    tr = Tracker(TrackerParams(accel_std=3e-3))
    dt, var = 0.037, 9e-6
    block = var * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
    np.testing.assert_allclose(tr.process_noise(dt), np.kron(np.eye(2), block), rtol=1e-12)
    np.testing.assert_allclose(tr.transition(dt)[0], [1.0, dt, 0.0, 0.0])


@pytest.mark.parametrize("dt", [1e-4, 1 / 30, 0.0517, 0.4])
def test_process_noise_and_transition_equal_filterpys_and_krons(dt):
    from filterpy.common import Q_discrete_white_noise

    tr = Tracker(TrackerParams(accel_std=2e-3))
    q = Q_discrete_white_noise(dim=2, dt=dt, var=4e-6, block_size=2)
    np.testing.assert_allclose(tr.process_noise(dt), q, rtol=1e-12, atol=0)
    f = np.kron(np.eye(2), np.array([[1.0, dt], [0.0, 1.0]]))
    np.testing.assert_array_equal(tr.transition(dt), f)
    b = np.kron(np.eye(2), np.array([[dt], [0.0]]))
    np.testing.assert_array_equal(tr._drive(dt), b)


def test_exact_measurements_of_a_straight_line_give_its_velocity():
    t, pos = _line()
    tr = Tracker(TrackerParams(measurement_std=1e-9))
    for tk, pk in zip(t, pos, strict=True):
        est = tr.update(tk, pk)
    np.testing.assert_allclose(est.velocity, [40e-6, -25e-6], rtol=1e-4)
    np.testing.assert_allclose(est.position, pos[-1], atol=1e-10)


def test_variable_dt():
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.02, 0.06, 80))
    v = np.array([30e-6, 50e-6])
    tr = Tracker(TrackerParams(measurement_std=1e-9))
    for tk in t:
        est = tr.update(tk, v * tk)
    np.testing.assert_allclose(est.velocity, v, rtol=1e-4)


def test_coasts_through_missed_frames_and_recovers():
    t, pos = _line(n=80)
    params = TrackerParams(max_misses=10)
    tr = Tracker(params)
    for k in range(40):
        tr.update(t[k], pos[k])
    statuses = []
    for k in range(40, 50):  # exactly max_misses frames without detection
        est = tr.update(t[k], None)
        statuses.append(est.status)
        assert np.linalg.norm(est.position - pos[k]) < 2e-6  # constant-velocity prediction
    assert statuses == ["coasting"] * 10 and not tr.lost
    est = tr.update(t[50], pos[50])
    assert est.status == "tracking" and est.accepted and est.segment == 0


def test_lost_then_reacquired():
    t, pos = _line(n=60)
    tr = Tracker(TrackerParams(max_misses=3))
    for k in range(20):
        tr.update(t[k], pos[k])
    for k in range(20, 24):
        est = tr.update(t[k], None)
    assert est.lost and tr.lost and est.status == "lost"
    assert tr.predict_position(t[25]) is None
    elsewhere = np.array([-1e-3, 1e-3])
    est = tr.update(t[25], elsewhere)
    assert est.status == "tracking" and est.segment == 1
    np.testing.assert_array_equal(est.position, elsewhere)


def test_outlier_is_gated_before_the_update():
    t, pos = _line()
    tr = Tracker()
    for k in range(30):
        tr.update(t[k], pos[k])
    x, p = tr.kf.x.copy(), tr.kf.P.copy()
    jump = pos[30] + [80e-6, 0.0]
    est = tr.update(t[30], jump)
    assert not est.accepted and est.status == "coasting"
    # independent check: the same prediction with a plain filterpy filter
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x, kf.P, kf.H, kf.R = x, p, tr.kf.H, tr.kf.R
    dt = t[30] - t[29]
    kf.predict(F=tr.transition(dt), Q=tr.process_noise(dt))
    y = jump - kf.H @ kf.x[:, 0]
    d2 = y @ np.linalg.inv(kf.H @ kf.P @ kf.H.T + kf.R) @ y
    assert est.mahalanobis2 == pytest.approx(d2, rel=1e-9)
    assert d2 > chi2.ppf(TrackerParams().gate_probability, 2)
    np.testing.assert_allclose(est.position, kf.x[[0, 2], 0])
    est = tr.update(t[31], pos[31])
    assert est.accepted and np.linalg.norm(est.position - pos[31]) < 2e-6


def test_gate_lets_normal_noise_through():
    rng = np.random.default_rng(3)
    t, pos = _line(n=300)
    params = TrackerParams(measurement_std=1e-6)
    tr = Tracker(params)
    acc = [
        tr.update(tk, pk + rng.normal(0, 1e-6, 2)).accepted for tk, pk in zip(t, pos, strict=True)
    ]
    assert np.mean(acc) > 0.99


def test_predict_position():
    t, pos = _line()
    tr = Tracker(TrackerParams(measurement_std=1e-9))
    assert tr.predict_position(0.0) is None
    for k in range(30):
        tr.update(t[k], pos[k])
    np.testing.assert_allclose(tr.predict_position(t[40]), pos[40], atol=1e-9)


def test_idle_without_measurements():
    tr = Tracker()
    est = tr.update(0.0, None)
    assert est.lost and est.status == "idle" and np.all(np.isnan(est.position))
    assert tr.update(0.1, [0.0, 0.0]).status == "tracking"


def _noisy_curve(seed=0, n=240):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(1 / 32, 1 / 26, n))
    truth = np.column_stack([1e-3 * np.sin(0.4 * t), 0.8e-3 * np.cos(0.3 * t)])
    z = truth + rng.normal(0, 2e-6, truth.shape)
    return t, truth, z


def test_filter_and_smoother_beat_the_raw_measurements():
    t, truth, z = _noisy_curve()
    z[100:108] = np.nan
    z[150] += 100e-6
    res = smooth(t, z, TrackerParams(measurement_std=2e-6, accel_std=2e-4))
    ok = ~np.isnan(z[:, 0])
    ok[150] = False

    def rms(a):
        return np.sqrt(np.mean(np.sum((a[ok] - truth[ok]) ** 2, axis=1)))

    assert not res.accepted[150] and not np.any(res.accepted[100:108])
    assert rms(res.position) < rms(res.filtered) < rms(z)
    assert np.all(res.segment == 0)
    # at the last frame the smoother equals the filter
    np.testing.assert_allclose(res.position[-1], res.filtered[-1])


def test_smooth_handles_a_lost_track_as_two_segments():
    t, _truth, z = _noisy_curve(n=120)
    z[40:70] = np.nan
    res = smooth(t, z, TrackerParams(max_misses=5))
    assert set(np.unique(res.segment)) == {-1, 0, 1}
    assert np.all(np.isnan(res.position[46:70]))
    assert np.all(np.isfinite(res.position[70:]))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"accel_std": 0.0},
        {"measurement_std": -1.0},
        {"gate_probability": 1.0},
        {"max_misses": -1},
        {"init_velocity_std": float("nan")},
    ],
)
def test_bad_params(kwargs):
    with pytest.raises(ParameterError):
        TrackerParams(**kwargs)


def test_bad_inputs():
    tr = Tracker()
    tr.update(1.0, [0.0, 0.0])
    with pytest.raises(ValueError, match="t"):
        tr.update(1.0, [0.0, 0.0])
    with pytest.raises(ValueError, match="t"):
        tr.update(float("nan"), None)
    with pytest.raises(ValueError, match="measurement"):
        tr.update(2.0, [0.0, np.nan])
    with pytest.raises(ValueError, match="measurement"):
        tr.update(2.0, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="measurements"):
        smooth([0.0, 1.0], [[0.0, 0.0]])
    with pytest.raises(ValueError, match="measurements"):
        smooth([0.0, 1.0], [[0.0, 0.0], [np.inf, 0.0]])
    with pytest.raises(ValueError, match="t"):
        smooth([], np.zeros((0, 2)))


def test_simulated_run_through_detector_and_tracker():
    from magcarrier.vision.accuracy import simulated_track

    run = simulated_track(duration=3.0, seed=1, drop_probability=0.1)
    n = run.t.size
    assert n == 90 and np.all(np.diff(run.t) > 0)
    assert run.measured.shape == run.filtered.shape == (n, 2)
    assert np.isnan(run.measured[:, 0]).sum() >= 3  # dropped frames
    assert np.all(np.isfinite(run.filtered[1:]))  # coasted through the drops
    assert run.rms("filtered") < 3e-6 and run.rms("smoothed") < 3e-6
    with pytest.raises(ParameterError, match="which"):
        run.rms("truth")
    with pytest.raises(ParameterError, match="duration"):
        simulated_track(duration=0.0)
    with pytest.raises(ParameterError, match="period"):
        simulated_track(period=-1.0)
    with pytest.raises(ParameterError, match="fps"):
        simulated_track(fps=0.0)
    with pytest.raises(ParameterError, match="drop_probability"):
        simulated_track(drop_probability=1.0)


def test_measurement_noise_from_the_detector():
    p = TrackerParams.from_detector(rms_px=0.1, pixel_size=7e-6, max_misses=4)
    assert p.measurement_std == pytest.approx(0.1 / np.sqrt(2) * 7e-6)
    assert p.max_misses == 4
    np.testing.assert_allclose(Tracker(p).kf.R, np.eye(2) * p.measurement_std**2)
    with pytest.raises(ParameterError, match="rms_px"):
        TrackerParams.from_detector(0.0, 7e-6)


def test_force_drive_predicts_an_overdamped_particle():
    """With v = F / c exactly, the driven prediction has no lag after a force step."""
    c = 6 * np.pi * 1e-3 * 50e-6
    dt = 1 / 30
    forces = np.repeat([[1e-11, 0.0], [-2e-11, 1e-11], [0.0, -1e-11]], 20, axis=0)
    pos = np.vstack([[0.0, 0.0], np.cumsum(forces / c * dt, axis=0)])
    t = np.arange(pos.shape[0]) * dt
    params = TrackerParams(measurement_std=1e-7, accel_std=1e-4, drag_coefficient=c)
    driven, free = Tracker(params), Tracker(params)
    driven.update(t[0], pos[0])
    free.update(t[0], pos[0])
    err_d, err_f = [], []
    for k in range(1, t.size):
        pd = driven.predict_position(t[k])
        est = driven.update(t[k], pos[k], force=forces[k - 1])
        err_d.append(np.linalg.norm(pd - pos[k]))
        pf = free.predict_position(t[k])
        free.update(t[k], pos[k])
        err_f.append(np.linalg.norm(pf - pos[k]))
    # the driven prediction holds the last command: exact except at the force steps
    assert max(err_d[1:20] + err_d[21:40]) < 1e-9
    assert max(err_f) > 100 * max(err_d[1:20])
    np.testing.assert_allclose(est.velocity, forces[-1] / c, atol=1e-9)
    with pytest.raises(ParameterError, match="drag_coefficient"):
        Tracker().update(0.0, [0.0, 0.0], force=[1e-11, 0.0])
    with pytest.raises(ParameterError, match="force"):
        driven.update(t[-1] + dt, None, force=[np.nan, 0.0])
    with pytest.raises(ParameterError, match="drag_coefficient"):
        TrackerParams(drag_coefficient=0.0)


def test_smoother_without_process_noise_is_the_least_squares_line():
    """With (almost) no process noise and a vague velocity prior, the RTS smoother of a
    constant-velocity track is the least-squares straight line through all measurements."""
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(1 / 40, 1 / 20, 50))
    sigma = 1e-6
    z = np.array([1e-4, 2e-4]) + np.outer(t, [40e-6, -25e-6]) + rng.normal(0, sigma, (50, 2))
    params = TrackerParams(measurement_std=sigma, accel_std=1e-12, init_velocity_std=1.0)
    res = smooth(t, z, params)
    assert res.accepted.all()
    for axis in range(2):
        slope, icpt = np.polyfit(t, z[:, axis], 1)
        np.testing.assert_allclose(
            res.position[:, axis], icpt + slope * t, rtol=0, atol=1e-3 * sigma
        )
        np.testing.assert_allclose(res.velocity[:, axis], slope, rtol=1e-6)
