"""Reference trajectories: arc-length resampling, timing, smooth start/stop, holding."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import quad

from magcarrier.planning.trajectory import (
    PAPER_SPEEDS,
    Trajectory,
    arc_length,
    resample_path,
    speed_profile,
)
from magcarrier.validation import ParameterError

L_PATH = np.array([[0.0, 0.0], [1e-3, 0.0], [1e-3, 1e-3]])  # length 2 mm, one corner


def test_arc_length_and_equal_spacing():
    np.testing.assert_allclose(arc_length(L_PATH), [0.0, 1e-3, 2e-3])
    r = resample_path(L_PATH, 5)
    np.testing.assert_allclose(
        r, [[0, 0], [0.5e-3, 0], [1e-3, 0], [1e-3, 0.5e-3], [1e-3, 1e-3]], atol=1e-18
    )


@given(
    st.lists(st.tuples(st.floats(-1e-3, 1e-3), st.floats(-1e-3, 1e-3)), min_size=2, max_size=12),
    st.integers(2, 50),
)
def test_resampled_points_lie_on_the_path_equally_spaced(pts, n):
    p = np.array(pts)
    if arc_length(p)[-1] < 1e-9:
        return
    r = resample_path(p, n)
    np.testing.assert_array_equal(r[0], p[0])
    np.testing.assert_allclose(r[-1], p[-1], atol=1e-15)
    # equal spacing in arc length: cumulative arc length of the original path at each point
    s = arc_length(p)
    keep = np.concatenate([[True], np.diff(s) > 0])
    si = np.linspace(0, s[-1], n)
    np.testing.assert_allclose(np.diff(si), s[-1] / (n - 1))
    ref = np.column_stack([np.interp(si, s[keep], p[keep, 0]), np.interp(si, s[keep], p[keep, 1])])
    np.testing.assert_allclose(r, ref)


def test_constant_speed_timing():
    tr = Trajectory.from_path(L_PATH, speed=PAPER_SPEEDS["sim_fast"], smooth=False)
    assert tr.duration == pytest.approx(2.0)  # 2 mm at 1 mm/s
    assert tr.average_speed == pytest.approx(1e-3, rel=1e-9)
    np.testing.assert_allclose(np.hypot(*tr.vel.T), 1e-3)
    p, v = tr.at(0.5)
    np.testing.assert_allclose(p, [0.5e-3, 0.0], atol=1e-15)
    np.testing.assert_allclose(v, [1e-3, 0.0])
    p, v = tr.at(1.5)
    np.testing.assert_allclose(p, [1e-3, 0.5e-3], atol=1e-15)
    np.testing.assert_allclose(v, [0.0, 1e-3], atol=1e-15)


def test_holds_start_before_and_goal_after():
    tr = Trajectory.from_path(L_PATH, speed=250e-6, t0=1.0)
    p, v = tr.at(np.array([-5.0, 0.999, tr.t[-1] + 3.0]))
    np.testing.assert_array_equal(p[0], L_PATH[0])
    np.testing.assert_array_equal(p[1], L_PATH[0])
    np.testing.assert_allclose(p[2], L_PATH[-1])
    np.testing.assert_array_equal(v, 0.0)
    assert tr.t[0] == 1.0


def test_at_shapes():
    tr = Trajectory.from_path(L_PATH, speed=1e-3)
    p, v = tr.at(np.zeros((3, 4)))
    assert p.shape == (3, 4, 2) and v.shape == (3, 4, 2)
    p, v = tr.at(0.3)
    assert p.shape == (2,)


def test_smooth_profile_keeps_average_speed_and_stops_smoothly():
    T, L = 4.0, 2e-3
    s, v = speed_profile(np.array([0.0, T]), T, L, smooth=True)
    np.testing.assert_allclose(s, [0.0, L], atol=1e-18)
    np.testing.assert_allclose(v, [0.0, 0.0], atol=1e-18)
    # the speed integrates to the length (quadrature, independent of the closed form)
    total, _ = quad(
        lambda t: float(speed_profile(t, T, L, smooth=True)[1]), 0, T, points=[0.4, 3.6]
    )
    assert total == pytest.approx(L, rel=1e-9)
    # and s is the integral of v everywhere
    for t in (0.1, 0.4, 1.7, 3.7, 3.95):
        kinks = [k for k in (0.4, 3.6) if k < t]
        part, _ = quad(
            lambda u: float(speed_profile(u, T, L, smooth=True)[1]), 0, t, points=kinks or None
        )
        assert float(speed_profile(t, T, L, smooth=True)[0]) == pytest.approx(
            part, rel=1e-9, abs=1e-18
        )


def test_smooth_trajectory_velocity_is_position_derivative():
    path = np.column_stack([np.linspace(0, 2e-3, 400), np.zeros(400)])
    tr = Trajectory.from_path(path, speed=1e-3, smooth=True)
    fd = np.gradient(tr.pos[:, 0], tr.t)  # second-order central differences at the samples
    np.testing.assert_allclose(tr.vel[:, 0], fd, atol=2e-3 * 1e-3)
    assert np.hypot(*tr.vel[0]) == 0.0 and np.hypot(*tr.vel[-1]) == 0.0
    assert tr.duration == pytest.approx(2.0)
    assert tr.vel[:, 0].max() == pytest.approx(1e-3 / 0.9)  # plateau raised for the ramps


def test_paper_sampling_period_mode():
    path = resample_path(L_PATH, 101)  # spacing 20 µm
    tr = Trajectory.from_path(path, sample_period=0.02, smooth=False)
    assert tr.average_speed == pytest.approx(20e-6 / 0.02)  # 1 mm/s
    np.testing.assert_allclose(np.diff(tr.t), 0.02)
    slow = Trajectory.from_path(path, sample_period=0.08, smooth=False)
    assert slow.duration == pytest.approx(4 * tr.duration)  # four times longer: 250 µm/s
    fast = Trajectory.from_path(path, sample_period=0.02, points_per_sample=2, smooth=False)
    assert fast.average_speed == pytest.approx(2e-3)


def test_hold():
    tr = Trajectory.hold([1e-3, 2e-3])
    p, v = tr.at(np.array([-1.0, 0.0, 10.0]))
    np.testing.assert_array_equal(p, [[1e-3, 2e-3]] * 3)
    np.testing.assert_array_equal(v, 0.0)
    assert tr.duration == 0.0 and tr.average_speed == 0.0


def test_arrays_are_read_only():
    tr = Trajectory.from_path(L_PATH, speed=1e-3)
    with pytest.raises(ValueError):
        tr.pos[0, 0] = 1.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({}, "exactly one"),
        ({"speed": 1e-3, "sample_period": 0.1}, "exactly one"),
        ({"speed": 0.0}, "speed"),
        ({"sample_period": -1.0}, "sample_period"),
        ({"sample_period": 0.1, "points_per_sample": 0}, "points_per_sample"),
        ({"speed": 1e-3, "ramp_fraction": 0.6}, "ramp_fraction"),
        ({"speed": 1e-3, "dt": 0.0}, "dt"),
    ],
)
def test_from_path_errors(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        Trajectory.from_path(L_PATH, **kwargs)


def test_path_errors():
    with pytest.raises(ParameterError, match="path"):
        Trajectory.from_path(np.zeros((1, 2)), speed=1e-3)
    with pytest.raises(ParameterError, match="path length"):
        Trajectory.from_path(np.zeros((3, 2)), speed=1e-3)
    with pytest.raises(ParameterError, match="path"):
        Trajectory.from_path(np.array([[0.0, np.nan], [1.0, 0.0]]), speed=1e-3)


@pytest.mark.parametrize(
    ("t", "pos", "vel", "match"),
    [
        ([0.0, 0.0], np.zeros((2, 2)), np.zeros((2, 2)), "strictly increasing"),
        ([0.0, np.inf], np.zeros((2, 2)), np.zeros((2, 2)), "finite"),
        ([], np.zeros((0, 2)), np.zeros((0, 2)), "n >= 1"),
        ([0.0, 1.0], np.zeros((3, 2)), np.zeros((2, 2)), "pos"),
        ([0.0, 1.0], np.zeros((2, 2)), np.zeros((2, 3)), "vel"),
        ([0.0, 1.0], np.zeros((2, 2)), np.full((2, 2), np.nan), "vel"),
    ],
)
def test_trajectory_validation(t, pos, vel, match):
    with pytest.raises(ParameterError, match=match):
        Trajectory(np.asarray(t, dtype=float), pos, vel)


def test_helper_errors():
    with pytest.raises(ParameterError, match="n"):
        resample_path(L_PATH, 1)
    with pytest.raises(ParameterError, match="path"):
        arc_length(np.zeros((0, 2)))
    with pytest.raises(ParameterError, match="duration"):
        speed_profile([0.0], 0.0, 1e-3, smooth=True)
    with pytest.raises(ParameterError, match="length"):
        speed_profile([0.0], 1.0, -1e-3, smooth=True)
    with pytest.raises(ParameterError, match="t0"):
        Trajectory.from_path(L_PATH, speed=1e-3, t0=float("nan"))
