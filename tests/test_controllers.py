"""Controllers: MIT rule vs Åström & Wittenmark Example 5.2, PID behaviour, NPID, A-NPID."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from magcarrier.control.controllers import (
    ANPID,
    NPID,
    PID,
    first_order_lag_step,
    mit_rule_step,
)
from magcarrier.validation import ParameterError

# --- Åström & Wittenmark (1995), Example 5.2: MRAS for a first-order system ------------------
A, B, AM, BM, GAMMA, PERIOD = 1.0, 0.5, 2.0, 2.0, 1.0, 20.0


def _uc(t: float) -> float:
    return 1.0 if (t % PERIOD) < PERIOD / 2 else -1.0


def _reference_ex52(t_end: float) -> np.ndarray:
    """Continuous MIT-rule MRAS by solve_ivp, integrated piecewise between input switches."""

    def rhs(t, s, uc):
        y, ym, fu, fy, th1, th2 = s
        u = th1 * uc - th2 * y
        e = y - ym
        return [
            -A * y + B * u,
            -AM * ym + BM * uc,
            AM * (uc - fu),
            AM * (y - fy),
            -GAMMA * fu * e,
            GAMMA * fy * e,
        ]

    s = np.zeros(6)
    t0 = 0.0
    out = []
    while t0 < t_end - 1e-12:
        t1 = min(t0 + PERIOD / 2, t_end)
        sol = solve_ivp(rhs, (t0, t1), s, args=(_uc(t0),), method="DOP853", rtol=1e-11, atol=1e-12)
        s = sol.y[:, -1]
        out.append(s.copy())
        t0 = t1
    return np.array(out)


def _discrete_ex52(t_end: float, dt: float) -> np.ndarray:
    """The same loop from our discrete building blocks (exact ZOH lags + MIT rule steps)."""
    y = ym = fu = fy = th1 = th2 = 0.0
    n_half = round(PERIOD / 2 / dt)
    out = []
    for k in range(round(t_end / dt)):
        uc = _uc(k * dt)
        u = th1 * uc - th2 * y
        e = y - ym
        th1_new = mit_rule_step(th1, GAMMA, e, fu, dt)
        th2_new = mit_rule_step(th2, GAMMA, e, -fy, dt)
        y_new = first_order_lag_step(y, u, dt, 1 / A, B / A)
        ym = first_order_lag_step(ym, uc, dt, 1 / AM, BM / AM)
        fu = first_order_lag_step(fu, uc, dt, 1 / AM)
        fy = first_order_lag_step(fy, y, dt, 1 / AM)
        y, th1, th2 = y_new, th1_new, th2_new
        if (k + 1) % n_half == 0:
            out.append([y, ym, fu, fy, th1, th2])
    return np.array(out, dtype=float)


@pytest.mark.slow
def test_mit_rule_reproduces_astrom_wittenmark_example_5_2():
    t_end = 100.0
    ref = _reference_ex52(t_end)
    ours = _discrete_ex52(t_end, 1e-3)
    assert ours.shape == ref.shape
    # θ1, θ2 at every switching instant agree to O(dt)
    np.testing.assert_allclose(ours[:, 4:], ref[:, 4:], atol=5e-3)
    # and move toward the ideal θ1 = bm/b = 4, θ2 = (am - a)/b = 2 (A&W Fig 5.4)
    assert abs(ref[-1, 4] - 4) < abs(ref[0, 4] - 4)
    assert abs(ref[-1, 5] - 2) < abs(ref[0, 5] - 2)
    assert 2.0 < ref[-1, 4] < 4.5 and 0.5 < ref[-1, 5] < 2.5


def test_first_order_lag_step_matches_closed_form():
    t = np.linspace(0, 2, 41)
    x = 0.0
    xs = [x]
    for _ in t[1:]:
        x = first_order_lag_step(x, 3.0, t[1] - t[0], 0.4, 2.0)
        xs.append(float(x))
    np.testing.assert_allclose(xs, 6.0 * (1 - np.exp(-t / 0.4)), rtol=1e-12, atol=1e-14)


# --- closed-loop helpers ------------------------------------------------------------------------


def _integrator_loop(ctrl, n, dt, disturbance=0.0, ref=1.0, gain=1.0, shape=()):
    """Plant x' = gain·u + d (exact for held u), position measured without noise."""
    state = ctrl.init_state(shape)
    x = np.zeros(shape)
    xs, us = [], []
    for _ in range(n):
        state, u = ctrl.step(state, np.full(shape, ref), x, dt)
        x = x + (gain * u + disturbance) * dt
        xs.append(x.copy())
        us.append(u.copy())
    return np.array(xs), np.array(us), state


def test_pid_with_integral_rejects_constant_disturbance():
    dt = 0.01
    pid = PID(kp=4.0, ki=3.0, kd=0.0)
    xs, _, _ = _integrator_loop(pid, 3000, dt, disturbance=-0.7)
    assert abs(xs[-1] - 1.0) < 1e-6
    p_only = PID(kp=4.0)
    xp, _, _ = _integrator_loop(p_only, 3000, dt, disturbance=-0.7)
    # P only leaves the offset d/kp (type-1 loop with a constant load)
    assert xp[-1] == pytest.approx(1.0 - 0.7 / 4.0, abs=1e-6)


def test_derivative_on_measurement_has_no_kick_on_a_reference_step():
    dt = 0.01
    for where, expect_kick in (("measurement", False), ("error", True)):
        pid = PID(kp=0.0, kd=1.0, derivative_on=where)
        s = pid.init_state(())
        s, _ = pid.step(s, 0.0, 0.0, dt)
        s, u = pid.step(s, 1.0, 0.0, dt)  # reference jumps, measurement constant
        assert (abs(float(u)) > 1.0) is expect_kick


def test_filtered_derivative_of_a_ramp():
    # derivative on measurement of y = v t through 1/(tf s+1): -kd v (1 - e^{-t/tf})
    dt, tf, v = 1e-3, 0.05, 2.0
    pid = PID(kp=0.0, kd=1.0, tf=tf)
    s = pid.init_state(())
    out = []
    for k in range(400):
        s, u = pid.step(s, 0.0, v * k * dt, dt)
        out.append(float(u))
    t = np.arange(400) * dt
    # the filtered signal lags the ramp; its backward difference tends to the slope
    np.testing.assert_allclose(out[-1], -v, rtol=1e-3)
    np.testing.assert_allclose(out[10:], -v * (1 - np.exp(-t[10:] / tf)), atol=0.05 * v)


def test_antiwindup_freezes_the_integral_while_saturated():
    dt = 0.01
    pid = PID(kp=1.0, ki=5.0, u_min=-0.2, u_max=0.2)
    xs, us, state = _integrator_loop(pid, 200, dt)
    assert np.all(np.abs(us) <= 0.2 + 1e-15)
    no_aw_integral = np.sum(1.0 - np.concatenate([[0.0], xs[:-1]])) * dt
    assert state.integral < 0.5 * no_aw_integral
    # the loop still converges to the set point, with limited overshoot
    xs2, _, _ = _integrator_loop(pid, 3000, dt)
    assert abs(xs2[-1] - 1.0) < 1e-4
    assert xs2.max() < 1.2


def test_bumpless_reset_continues_from_the_given_output():
    pid = PID(kp=2.0, ki=1.5, kd=0.3, tf=0.02)
    s = pid.init_state(3)
    r = np.array([0.5, -0.2, 1.0])
    y = np.array([0.1, 0.0, 0.7])
    u0 = np.array([0.3, -1.0, 2.0])
    s = pid.bumpless(s, r, y, u0)
    _, u = pid.step(s, r, y, 0.01)
    np.testing.assert_allclose(u, u0, rtol=1e-12)
    # with ki = 0 nothing can be absorbed: the output is the P term
    s2 = PID(kp=2.0).bumpless(PID(kp=2.0).init_state(3), r, y, u0)
    _, u2 = PID(kp=2.0).step(s2, r, y, 0.01)
    np.testing.assert_allclose(u2, 2.0 * (r - y))


@given(
    e=st.floats(-1e-3, 1e-3),
    w=st.floats(0, 5e3),
)
def test_npid_adds_cosh_terms_to_the_gains(e, w):
    npid = NPID(kp=2.0, ki=0.0, kd=0.0, w1=w)
    _, u = npid.step(npid.init_state(()), e, 0.0, 0.01)
    assert float(u) == pytest.approx((2.0 + np.cosh(w * e)) * e, rel=1e-12, abs=1e-300)


def test_npid_scales_the_cosh_terms():
    npid = NPID(kp=2.0, w1=300.0, v1=0.25, v2=0.0, v3=0.0)
    _, u = npid.step(npid.init_state(()), 1e-3, 0.0, 0.01)
    assert float(u) == pytest.approx((2.0 + 0.25 * np.cosh(0.3)) * 1e-3, rel=1e-12)


def test_npid_with_zero_weights_is_a_pid_with_unit_larger_gains():
    npid = NPID(kp=1.0, ki=0.5, kd=0.2, tf=0.01)
    pid = PID(kp=2.0, ki=1.5, kd=1.2, tf=0.01)
    a, _, _ = _integrator_loop(npid, 300, 0.01)
    b, _, _ = _integrator_loop(pid, 300, 0.01)
    np.testing.assert_allclose(a, b, rtol=1e-12)


def test_batch_of_gains_equals_single_runs():
    kps = np.array([0.5, 1.0, 3.0])
    kis = np.array([0.0, 0.4, 1.0])
    batch = PID(kp=kps, ki=kis, kd=0.1, tf=0.02, u_min=-1, u_max=1)
    xb, ub, _ = _integrator_loop(batch, 400, 0.01, disturbance=0.1, shape=(3,))
    for j in range(3):
        single = PID(kp=kps[j], ki=kis[j], kd=0.1, tf=0.02, u_min=-1, u_max=1)
        xs, us, _ = _integrator_loop(single, 400, 0.01, disturbance=0.1)
        np.testing.assert_array_equal(xb[:, j], xs)
        np.testing.assert_array_equal(ub[:, j], us)


def _anpid_run(ctrl, n, dt, plant_gain=1.0, tau=0.05):
    """First-order-on-velocity plant K/(Ts+1) integrated exactly, tracking a sine."""
    s = ctrl.init_state(())
    x = v = 0.0
    ems, kps = [], []
    for k in range(n):
        r = np.sin(0.5 * k * dt)
        s, u = ctrl.step(s, r, x, dt)
        a = np.exp(-dt / tau)
        vt = plant_gain * float(u)
        x = x + vt * dt + (v - vt) * tau * (1 - a)
        v = vt + (v - vt) * a
        ems.append(float(s.model_error))
        kps.append(float(s.kp))
    return np.array(ems), np.array(kps)


@pytest.mark.slow
def test_anpid_model_error_shrinks_and_gains_are_logged():
    dt = 1 / 30
    ctrl = ANPID(kp=0.3, gamma1=20.0, tm=0.3, v1=0, v2=0, v3=0)
    ems, kps = _anpid_run(ctrl, 1800, dt)
    first = np.sqrt(np.mean(ems[:300] ** 2))
    last = np.sqrt(np.mean(ems[-300:] ** 2))
    assert last < 0.5 * first
    assert kps[-1] > kps[0]  # k_p grew toward the reference model's speed
    fixed = ANPID(kp=0.3, tm=0.3, v1=0, v2=0, v3=0)  # γ = 0: no adaptation, the gain stays put
    ems0, kps0 = _anpid_run(fixed, 1800, dt)
    np.testing.assert_array_equal(kps0, 0.3)
    assert np.sqrt(np.mean(ems0[-300:] ** 2)) > 2 * last


def test_anpid_gains_respect_projection_bounds():
    ctrl = ANPID(kp=0.3, gamma1=1e4, tm=0.3, gain_min=0.1, gain_max=0.5, v1=0, v2=0, v3=0)
    _, kps = _anpid_run(ctrl, 300, 1 / 30)
    assert kps.min() >= 0.1 and kps.max() <= 0.5


def test_anpid_sensitivities_follow_eq_31_to_34():
    # with constant error e the filters are closed-form: σ_p = K²e(1-e^{-t/Tm}), σ_i = ∫σ_p
    ctrl = ANPID(kp=0.0, tm=0.2, plant_gain=2.0)
    s = ctrl.init_state(())
    dt = 0.01
    e = 0.3
    for _ in range(50):
        s, _ = ctrl.step(s, e, 0.0, dt)
    t = 50 * dt
    k2 = 4.0
    assert float(s.sens_p) == pytest.approx(k2 * e * (1 - np.exp(-t / 0.2)), rel=1e-12)
    assert float(s.sens_i) == pytest.approx(k2 * e * (t - 0.2 * (1 - np.exp(-t / 0.2))), rel=1e-12)


@pytest.mark.parametrize(
    ("factory", "name"),
    [
        (lambda: PID(kp=-1.0), "kp"),
        (lambda: PID(ki=np.array([1.0, np.nan])), "ki"),
        (lambda: PID(kd=-0.1), "kd"),
        (lambda: PID(tf=-1.0), "tf"),
        (lambda: PID(u_min=1.0, u_max=0.0), "u_max"),
        (lambda: PID(derivative_on="setpoint"), "derivative_on"),
        (lambda: NPID(w2=-1.0), "w2"),
        (lambda: NPID(v1=-1.0), "v1"),
        (lambda: ANPID(gamma3=-1.0), "gamma3"),
        (lambda: ANPID(tm=0.0), "tm"),
        (lambda: ANPID(km=-1.0), "km"),
        (lambda: ANPID(gain_min=1.0, gain_max=0.5), "gain_max"),
        (lambda: ANPID(gain_min=-1.0), "gain_min"),
        (lambda: ANPID(plant_gain=0.0), "plant_gain"),
        (lambda: PID(u_min=float("nan")), "u_min"),
        (lambda: PID(u_min=1.0, u_max=1.0), "u_max"),
        (lambda: PID(kp=[1.0, float("nan")]), "kp"),
    ],
)
def test_invalid_parameters_name_the_parameter(factory, name):
    with pytest.raises(ParameterError, match=name):
        factory()


@pytest.mark.parametrize("dt", [0.0, -0.01, float("nan")])
def test_invalid_sample_period(dt):
    pid = PID()
    with pytest.raises(ParameterError, match="dt"):
        pid.step(pid.init_state(()), 1.0, 0.0, dt)


# --- normalised MIT rule (Åström & Wittenmark 1995, §5.3–5.4) -----------------------------------
# Adaptation of a feedforward gain: plant y = k·G(s)·θ·u_c, model y_m = k0·G(s)·u_c with
# G(s) = 1/(s² + a1 s + a2), MIT rule dθ/dt = -γ e y_m. For a constant u_c = u0 the linearised
# loop has the characteristic polynomial s³ + a1 s² + a2 s + γ k k0 u0²/a2 (A&W §5.3), stable
# iff γ k k0 u0² < a1 a2² (Routh): the plain rule's stability depends on the amplitude. The
# normalised rule replaces γ by γ/(α + y_m0²) (y_m0 = k0 u0/a2), so the condition becomes
# γ k k0 u0²/(α + u0²) < a1 a2² (here a2 = k0 = 1), true for every u0 when γ < 1.
FF_A1, FF_A2, FF_K, FF_K0 = 1.0, 1.0, 1.0, 1.0


def _feedforward_mras(u0: float, gamma: float, alpha: float | None, t_end: float = 60.0):
    """θ(t) of the feedforward-gain MRAS, plant and model discretised exactly (scipy ZOH)."""
    from scipy.signal import cont2discrete

    dt = 0.01
    a = np.array([[0.0, 1.0], [-FF_A2, -FF_A1]])
    b = np.array([[0.0], [1.0]])
    ad, bd, *_ = cont2discrete((a, b, np.array([[1.0, 0.0]]), np.zeros((1, 1))), dt, "zoh")
    x = np.zeros(2)
    xm = np.zeros(2)
    theta = 0.0
    out = []
    for _ in range(round(t_end / dt)):
        y, ym = x[0], xm[0]
        theta_new = float(mit_rule_step(theta, gamma, y - ym, ym, dt, alpha=alpha))
        x = ad @ x + bd[:, 0] * FF_K * theta * u0
        xm = ad @ xm + bd[:, 0] * FF_K0 * u0
        theta = theta_new
        out.append(theta)
        if not np.isfinite(theta) or abs(theta) > 1e3:
            break
    return np.array(out)


@pytest.mark.parametrize(("u0", "stable"), [(0.5, True), (0.89, True), (1.12, False), (3.0, False)])
def test_plain_mit_rule_stability_depends_on_amplitude_as_routh_predicts(u0, stable):
    # γ = 1: the Routh bound is u0² < a1·a2²/(γ·k·k0) = 1
    th = _feedforward_mras(u0, 1.0, None, t_end=150.0)
    if stable:
        assert abs(th[-1] - FF_K0 / FF_K) < 0.05
    else:
        assert len(th) < 15000 or abs(th[-1]) > 50  # grows without bound


@pytest.mark.slow
@pytest.mark.parametrize("u0", [0.5, 3.0, 30.0])
def test_normalised_mit_rule_is_stable_for_large_amplitudes(u0):
    # normalised: the loop gain is γ·u0²/(α + u0²) < γ = 0.5 < 1 for every u0
    th = _feedforward_mras(u0, 0.5, 1e-2, t_end=150.0)
    assert len(th) == 15000 and np.all(np.isfinite(th))
    assert abs(th[-1] - FF_K0 / FF_K) < 0.02


@pytest.mark.slow
def test_normalised_mit_rule_is_amplitude_invariant():
    a = _feedforward_mras(3.0, 0.5, 1e-12)
    b = _feedforward_mras(300.0, 0.5, 1e-12)
    np.testing.assert_allclose(a, b, atol=1e-6)
    # the plain rule is not: the same γ/u0² product differs by 10⁴
    assert len(_feedforward_mras(3.0, 0.01, None)) == 6000
    assert len(_feedforward_mras(300.0, 0.01, None)) < 6000


def test_mit_rule_step_normalised_closed_form():
    got = mit_rule_step(1.0, 2.0, 0.3, 0.4, 0.01, alpha=0.09)
    assert float(got) == pytest.approx(1.0 - 2.0 * 0.01 * 0.3 * 0.4 / (0.09 + 0.16), rel=1e-14)
    # the update is bounded by γ·dt·|e_m|/(2 sqrt(α)) whatever the sensitivity
    sig = np.logspace(-6, 6, 49)
    step = np.abs(mit_rule_step(0.0, 1.0, 1.0, sig, 1.0, alpha=1e-4))
    assert np.all(step <= 1.0 / (2 * np.sqrt(1e-4)) * (1 + 1e-12))


def _anpid_step_response(ctrl, amplitude, n=600, dt=1 / 30):
    """Integrator plant x' = u (exact), reference step of ``amplitude`` at t = 0."""
    s = ctrl.init_state(())
    x = 0.0
    s, _ = ctrl.step(s, 0.0, 0.0, dt)  # start the model and filters at rest
    kps, kis, xs = [], [], []
    for _ in range(n):
        s, u = ctrl.step(s, amplitude, x, dt)
        x = x + float(u) * dt
        kps.append(float(s.kp))
        kis.append(float(s.ki))
        xs.append(x)
    return np.array(kps), np.array(kis), np.array(xs)


def test_anpid_normalised_adaptation_is_amplitude_invariant_where_the_plain_rule_diverges():
    kw = dict(kp=1.0, ki=0.5, tm=0.5, gamma1=2.0, gamma2=1.0, v1=0, v2=0, v3=0, gain_max=20.0)
    norm = ANPID(**kw, adaptation="normalized", alpha=1e-20)
    small = _anpid_step_response(norm, 1e-4)
    large = _anpid_step_response(norm, 1e-1)
    # (α = 1e-20 m² only matters where σ crosses zero)
    np.testing.assert_allclose(small[0], large[0], rtol=1e-4)
    np.testing.assert_allclose(small[1], large[1], rtol=1e-4)
    np.testing.assert_allclose(small[2] / 1e-4, large[2] / 1e-1, rtol=1e-4)
    assert abs(large[2][-1] / 1e-1 - 1.0) < 0.02  # the loop settles on the step
    # the plain rule with the γ that are mild at 1e-4 m runs its gains into the bounds at 0.1 m
    plain = ANPID(**{**kw, "gamma1": 2e6, "gamma2": 1e6})
    p_small = _anpid_step_response(plain, 1e-4)
    p_large = _anpid_step_response(plain, 1e-1)
    assert p_small[0].max() < 5.0 and abs(p_small[2][-1] / 1e-4 - 1.0) < 0.05
    # its gain path scales with the amplitude squared: k_p swings into a projection bound
    assert p_large[0].min() == 0.0 or p_large[0].max() == 20.0
    assert np.max(np.abs(p_large[0] - p_small[0])) > 5.0


@pytest.mark.parametrize(
    ("factory", "name"),
    [
        (lambda: ANPID(adaptation="sigma"), "adaptation"),
        (lambda: ANPID(alpha=0.0), "alpha"),
        (lambda: ANPID(alpha=float("inf")), "alpha"),
        (lambda: mit_rule_step(0.0, 1.0, 1.0, 1.0, 0.1, alpha=-1.0), "alpha"),
    ],
)
def test_invalid_normalisation_parameters_name_the_parameter(factory, name):
    with pytest.raises(ParameterError, match=name):
        factory()


def test_eq24_terms_at_a_size_that_matters_follow_the_closed_form():
    # P-only NPID on x' = u with w·e(0) = 3: the applied gain is k_p + v·cosh(w e) at every
    # sample, so the error follows e_{k+1} = e_k (1 - dt (k_p + v cosh(w e_k))) exactly;
    # at the start the τ term is v·cosh(3) ≈ 10 v, i.e. 50 % of k_p here
    kp, v, dt, ref = 2.0, 0.1, 0.01, 1.0
    w = 3.0 / ref
    npid = NPID(kp=kp, w1=w, v1=v, v2=0.0, v3=0.0)
    xs, _, state = _integrator_loop(npid, 200, dt, ref=ref)
    e = [ref]
    for _ in range(200):
        e.append(e[-1] * (1 - dt * (kp + v * np.cosh(w * e[-1]))))
    np.testing.assert_allclose(ref - xs, e[1:], rtol=1e-12, atol=1e-15)
    assert (v * np.cosh(w * ref)) / kp == pytest.approx(0.5034, abs=1e-4)
    assert float(state.kp_eff) == pytest.approx(kp + v * np.cosh(w * e[-2]), rel=1e-12)
    # it converges faster than the PID with the gain at e = 0 (k_p + v) and slower than one
    # with the gain at e(0): the gain schedules with |e|
    lo, _, _ = _integrator_loop(PID(kp=kp + v), 200, dt, ref=ref)
    hi, _, _ = _integrator_loop(PID(kp=kp + v * np.cosh(3.0)), 200, dt, ref=ref)
    k = 50
    assert abs(ref - hi[k]) < abs(ref - xs[k]) < abs(ref - lo[k])
