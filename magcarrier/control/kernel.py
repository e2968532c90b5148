"""Compiled closed-loop kernel: the simulator's tick loop for a whole batch, in numba.

:func:`magcarrier.control.simulator.simulate` has two engines that compute the same
loop (camera → controller → allocation → plant sub-steps → run monitor): the numpy
reference (``engine="numpy"``, one vectorised numpy call per stage and tick, the batch
on the leading axis) and this kernel (``engine="numba"``), which loops over ticks and
sub-steps *per run* in compiled code and over the runs with ``numba.prange`` (threads;
``numba.set_num_threads`` sets how many). The arithmetic is written in the order of the
numpy stages (:mod:`magcarrier.control.controllers`, :mod:`magcarrier.control.allocation`,
:mod:`magcarrier.control.plant`, :mod:`magcarrier.control.disturbances`,
:mod:`magcarrier.physics.actuation`); the two engines agree to rounding (the tests
assert ≤ 1 nm on every trajectory) and a run's result does not depend on the batch it
is in (each run is computed alone).

What the kernel evaluates less often than the numpy path, with the same value: only
the (at most two) coils with a non-zero current enter the superposed field, and the
per-coil unit force is evaluated only for the two coils the command's signs select.
Where it rounds differently: the bicubic sums run channel-innermost (contiguous
coefficients) and the meniscus profile uses ``e^{-(w∓p)/ℓc} = e^{-w/ℓc}·e^{±p/ℓc}``
(one exponential per axis instead of two), so the engines agree to rounding, not bit
for bit.

Random numbers are drawn by the caller (numpy, per-run streams) and passed in, so
both engines consume identical noise. The first call compiles the kernel (several
seconds) and caches the machine code on disk (``cache=True``: ``__pycache__`` beside
this module, or ``NUMBA_CACHE_DIR``); :func:`compile_seconds` reports the time the
first call of this process spent compiling or loading it.
"""

from __future__ import annotations

import time

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ALLOC_FORCE_CONST",
    "ALLOC_FORCE_MAP",
    "ALLOC_PAPER",
    "CTRL_ANPID",
    "CTRL_NPID",
    "CTRL_PID",
    "PLANT_FULL",
    "PLANT_PAPER",
    "STOP_CODES",
    "compile_seconds",
    "run_batch",
]

CTRL_PID, CTRL_NPID, CTRL_ANPID = 0, 1, 2
"""Controller kinds."""
ALLOC_PAPER, ALLOC_FORCE_CONST, ALLOC_FORCE_MAP = 0, 1, 2
"""Allocation kinds: output = current; force with the constant ``a·b``; force on the map."""
PLANT_PAPER, PLANT_FULL = 0, 1
"""Plant kinds."""
STOP_CODES = {1: "non_finite", 2: "left_reservoir", 3: "runaway"}
"""Kernel stop codes → :data:`magcarrier.control.run_limits.STOP_OUTCOMES` (0: not stopped)."""

_compile_s: float | None = None


@numba.njit(cache=True, inline="always")
def _cell(q: float, hw: float, scale: float, ncell: int) -> tuple[int, float]:
    """Cell index and centred coordinate of one coordinate (ActuationMap._channels)."""
    qc = min(max(q, -hw), hw)
    s = (qc + hw) * scale
    c = min(int(s), ncell - 1)
    return c, s - c - 0.5


@numba.njit(cache=True)
def _coil_channels(coeffs, cx, cy, ux, uy, k, out):  # pragma: no cover - compiled
    """The 6 channels of coil ``k`` at one point into ``out`` (6,): Σ_ab u^a v^b c_ab."""
    o0 = o1 = o2 = o3 = o4 = o5 = 0.0
    ch = 6 * k
    pu = 1.0
    for a in range(4):
        w = pu
        for b in range(4):
            o0 += w * coeffs[cx, cy, a, b, ch]
            o1 += w * coeffs[cx, cy, a, b, ch + 1]
            o2 += w * coeffs[cx, cy, a, b, ch + 2]
            o3 += w * coeffs[cx, cy, a, b, ch + 3]
            o4 += w * coeffs[cx, cy, a, b, ch + 4]
            o5 += w * coeffs[cx, cy, a, b, ch + 5]
            w *= uy
        pu *= ux
    out[0] = o0
    out[1] = o1
    out[2] = o2
    out[3] = o3
    out[4] = o4
    out[5] = o5


@numba.njit(cache=True)
def _one_run(  # pragma: no cover - compiled
    j,
    n,
    substeps,
    lat,
    dt,
    ref,
    start,
    noise,
    kicks,
    has_kicks,
    ctrl_kind,
    g,
    cs,
    alloc_kind,
    model_coeffs,
    map_geom,
    model_a,
    ab_const,
    i_max,
    quantum,
    plant_kind,
    plant_coeffs,
    plant_geom,
    plant_gain,
    men,
    step,
    mon,
    log_pos,
    log_vel,
    log_meas,
    log_cmd,
    log_cur,
    log_gains,
    log_em,
    res_i,
):
    """Simulate run ``j`` of the batch over all ``n`` ticks (see :func:`run_batch`)."""
    # controller scalars
    tf, u_min, u_max, d_meas = cs[0], cs[1], cs[2], cs[3] > 0.5
    km, tm, kgain, gmin, gmax, normed, alpha = cs[4], cs[5], cs[6], cs[7], cs[8], cs[9], cs[10]
    falpha = 1.0 if tf == 0 else -np.expm1(-dt / tf)
    sign = -1.0 if d_meas else 1.0
    k2 = kgain**2
    a_tm = np.exp(-dt / tm)
    if normed > 0.5:
        a_p, a_i, a_d = alpha, alpha * tm**2, alpha / tm**2
    else:
        a_p = a_i = a_d = 0.0
    # step, monitor, meniscus
    c_drag, lag, decay, h = step[0], step[1], step[2], step[3]
    mon_hw, mon_max = mon[0], mon[1]
    men_on, men_lc, men_w, men_h0, men_str, men_weight = (
        men[0] > 0.5,
        men[1],
        men[2],
        men[3],
        men[4],
        men[5],
    )
    men_slope = men_h0 / men_lc
    men_ew = np.exp(-men_w / men_lc)
    m_hw, m_scale, m_ncell = map_geom[0], map_geom[1], int(map_geom[2])
    p_hw, p_scale, p_ncell = plant_geom[0], plant_geom[1], int(plant_geom[2])
    a2 = 2.0 * model_a
    chp = np.empty(6)
    chq = np.empty(6)
    ring = np.empty((lat + 1, 2))
    frame0 = np.empty(2)
    pos = np.empty(2)
    vel = np.zeros(2)
    last = np.empty(2)
    f = np.empty(2)
    u = np.empty(2)
    y = np.empty(2)
    cur = np.empty(4)
    mag = np.empty(2)
    for ax in range(2):
        pos[ax] = start[j, ax]
        last[ax] = start[j, ax]
    # controller state per axis
    integ = np.zeros(2)
    filt = np.zeros(2)
    kp = np.empty(2)
    ki = np.empty(2)
    kd = np.empty(2)
    ym = np.zeros(2)
    sp = np.zeros(2)
    si = np.zeros(2)
    for ax in range(2):
        kp[ax] = g[0, j, ax]
        ki[ax] = g[1, j, ax]
        kd[ax] = g[2, j, ax]
    started = False
    diverged_at = -1
    stop_tick = -1
    stop_code = 0
    for k in range(n):
        # 1. camera: log the state, take a frame, read the delayed one
        for ax in range(2):
            log_pos[j, k, ax] = pos[ax]
            log_vel[j, k, ax] = vel[ax]
            fr = pos[ax] + noise[j, k, ax]
            ring[k % (lat + 1), ax] = fr
            if k == 0:
                frame0[ax] = fr
        for ax in range(2):
            y[ax] = ring[(k - lat) % (lat + 1), ax] if k >= lat else frame0[ax]
        # 2. controller, per axis
        bad_any = False
        for ax in range(2):
            log_gains[0, j, k, ax] = kp[ax]
            log_gains[1, j, k, ax] = ki[ax]
            log_gains[2, j, k, ax] = kd[ax]
            r = ref[j, k, ax]
            yy = y[ax]
            e = r - yy
            sig = yy if d_meas else e
            prev_f = filt[ax] if started else sig
            fnew = prev_f + falpha * (sig - prev_f)
            deriv = sign * (fnew - prev_f) / dt
            t1 = t2 = t3 = 0.0
            if ctrl_kind != CTRL_PID:
                t1 = g[6, j, ax] * np.cosh(g[3, j, ax] * e)
                t2 = g[7, j, ax] * np.cosh(g[4, j, ax] * e)
                t3 = g[8, j, ax] * np.cosh(g[5, j, ax] * e)
            kpe = kp[ax] + t1
            kie = ki[ax] + t2
            kde = kd[ax] + t3
            base = kpe * e + kde * deriv
            z_new = integ[ax] + e * dt
            u_try = base + kie * z_new
            wind = (u_try > u_max and e > 0) or (u_try < u_min and e < 0)
            uu = min(max(base + kie * integ[ax], u_min), u_max)
            if ctrl_kind == CTRL_ANPID:
                ymo = ym[ax] if started else yy
                spo = sp[ax] if started else 0.0
                sio = si[ax] if started else 0.0
                em = yy - ymo
                sd = (k2 * e - spo) / tm
                gp = em * spo
                gi = em * sio
                gd = em * sd
                if normed > 0.5:
                    gp = gp / (a_p + spo * spo)
                    gi = gi / (a_i + sio * sio)
                    gd = gd / (a_d + sd * sd)
                kp[ax] = min(max(kp[ax] - g[9, j, ax] * dt * gp, gmin), gmax)
                ki[ax] = min(max(ki[ax] - g[10, j, ax] * dt * gi, gmin), gmax)
                kd[ax] = min(max(kd[ax] - g[11, j, ax] * dt * gd, gmin), gmax)
                target = k2 * e
                si[ax] = sio + target * dt + (spo - target) * tm * (1.0 - a_tm)
                sp[ax] = target + (spo - target) * a_tm
                tr = km * r
                ym[ax] = tr + (ymo - tr) * a_tm
                log_em[j, k, ax] = em
            if not wind:
                integ[ax] = z_new
            filt[ax] = fnew
            if not np.isfinite(uu):
                bad_any = True
                uu = 0.0
            u[ax] = uu
            log_gains[3, j, k, ax] = kpe
            log_gains[4, j, k, ax] = kie
            log_gains[5, j, k, ax] = kde
        started = True
        if bad_any and diverged_at < 0:
            diverged_at = k
        # 3. allocation
        for ax in range(2):
            mag[ax] = 0.0
        if alloc_kind == ALLOC_PAPER:
            for ax in range(2):
                mag[ax] = abs(u[ax])
        else:
            kp_coil = 0 if u[0] >= 0 else 1
            kq_coil = 2 if u[1] >= 0 else 3
            if alloc_kind == ALLOC_FORCE_CONST:
                per0 = ab_const
                per1 = ab_const
            else:
                cx, ux = _cell(y[0], m_hw, m_scale, m_ncell)
                cy, uy = _cell(y[1], m_hw, m_scale, m_ncell)
                _coil_channels(model_coeffs, cx, cy, ux, uy, kp_coil, chp)
                _coil_channels(model_coeffs, cx, cy, ux, uy, kq_coil, chq)
                # unit force 2a Σ_c J[c, j] B[c]: x of coil p, y of coil q (signed by side)
                per0 = a2 * (chp[2] * chp[0] + chp[4] * chp[1])
                per1 = a2 * (chq[3] * chq[0] + chq[5] * chq[1])
                if u[0] < 0:
                    per0 = -per0
                if u[1] < 0:
                    per1 = -per1
            mag[0] = np.sqrt(abs(u[0]) / per0) if per0 > 0 else 0.0
            mag[1] = np.sqrt(abs(u[1]) / per1) if per1 > 0 else 0.0
            if alloc_kind == ALLOC_FORCE_MAP and u[0] != 0 and u[1] != 0:
                _refine(u, mag, chp, chq, a2, res_i)
        for ax in range(2):
            mag[ax] = min(mag[ax], i_max)
        cur[0] = mag[0] if u[0] > 0 else 0.0
        cur[1] = mag[0] if u[0] < 0 else 0.0
        cur[2] = mag[1] if u[1] > 0 else 0.0
        cur[3] = mag[1] if u[1] < 0 else 0.0
        if quantum > 0:
            for c in range(4):
                cur[c] = np.rint(cur[c] / quantum) * quantum
        for ax in range(2):
            log_meas[j, k, ax] = y[ax]
            log_cmd[j, k, ax] = u[ax]
        for c in range(4):
            log_cur[j, k, c] = cur[c]
        # 4. plant sub-steps
        for s in range(substeps):
            if plant_kind == PLANT_PAPER:
                f[0] = plant_gain[j] * (cur[0] - cur[1])
                f[1] = plant_gain[j] * (cur[2] - cur[3])
            else:
                cx, ux = _cell(pos[0], p_hw, p_scale, p_ncell)
                cy, uy = _cell(pos[1], p_hw, p_scale, p_ncell)
                m0 = m1 = m2 = m3 = m4 = m5 = 0.0
                for coil in range(4):
                    ic = cur[coil]
                    if ic != 0.0:
                        _coil_channels(plant_coeffs, cx, cy, ux, uy, coil, chp)
                        m0 += ic * chp[0]
                        m1 += ic * chp[1]
                        m2 += ic * chp[2]
                        m3 += ic * chp[3]
                        m4 += ic * chp[4]
                        m5 += ic * chp[5]
                f[0] = plant_gain[j] * (2.0 * (m0 * m2 + m1 * m4))
                f[1] = plant_gain[j] * (2.0 * (m0 * m3 + m1 * m5))
            if men_on:  # e^{-(w∓p)/ℓc} = e^{-w/ℓc}·e^{±p/ℓc}: one exp per axis
                e0 = np.exp(pos[0] / men_lc)
                e1 = np.exp(pos[1] / men_lc)
                g0 = men_slope * (men_ew * e0 - men_ew / e0)
                g1 = men_slope * (men_ew * e1 - men_ew / e1)
                nrm = np.sqrt(1.0 + (g0 * g0 + g1 * g1))
                f[0] += -men_str * men_weight * g0 / nrm
                f[1] += -men_str * men_weight * g1 / nrm
            for ax in range(2):
                v_inf = f[ax] / c_drag
                dv = vel[ax] - v_inf
                pos[ax] = pos[ax] + v_inf * h + dv * lag
                vel[ax] = v_inf + dv * decay
                if has_kicks:
                    pos[ax] += kicks[j, k, s, ax]
        # 5. run monitor (magcarrier.control.run_limits.RunMonitor.check)
        if stop_tick < 0:
            finite = np.isfinite(pos[0]) and np.isfinite(pos[1])
            finite = finite and np.isfinite(vel[0]) and np.isfinite(vel[1])
            if not finite:
                stop_code = 1
            elif abs(pos[0]) > mon_hw or abs(pos[1]) > mon_hw:
                stop_code = 2
            elif bad_any or diverged_at >= 0 or max(abs(u[0]), abs(u[1])) > mon_max:
                stop_code = 3
            if stop_code > 0:
                stop_tick = k
            else:
                last[0] = pos[0]
                last[1] = pos[1]
        if stop_tick >= 0:
            for ax in range(2):
                pos[ax] = last[ax]
                vel[ax] = 0.0
    return stop_tick, stop_code, diverged_at


@numba.njit(cache=True)
def _refine(u, mag, chp, chq, a2, iterations):  # pragma: no cover - compiled
    """Newton refinement of the two driven coils (allocation._refine) for one run."""
    # fp = a2 J_pᵀ B_p, fq = a2 J_qᵀ B_q, g = a2 (J_pᵀ B_q + J_qᵀ B_p); J[c, j] = ch[2 + 2c + j]
    fp0 = a2 * (chp[2] * chp[0] + chp[4] * chp[1])
    fp1 = a2 * (chp[3] * chp[0] + chp[5] * chp[1])
    fq0 = a2 * (chq[2] * chq[0] + chq[4] * chq[1])
    fq1 = a2 * (chq[3] * chq[0] + chq[5] * chq[1])
    g0 = a2 * ((chp[2] * chq[0] + chp[4] * chq[1]) + (chq[2] * chp[0] + chq[4] * chp[1]))
    g1 = a2 * ((chp[3] * chq[0] + chp[5] * chq[1]) + (chq[3] * chp[0] + chq[5] * chp[1]))
    ip, iq = mag[0], mag[1]
    r0x = ip**2 * fp0 + iq**2 * fq0 + (ip * iq) * g0 - u[0]
    r0y = ip**2 * fp1 + iq**2 * fq1 + (ip * iq) * g1 - u[1]
    rn0 = np.sqrt(r0x * r0x + r0y * r0y)
    tol = 1e-10 * np.sqrt(u[0] * u[0] + u[1] * u[1])
    rx, ry = r0x, r0y
    active = rn0 > tol
    for _ in range(iterations[0]):
        if not active:
            break
        c1x = 2 * ip * fp0 + iq * g0
        c1y = 2 * ip * fp1 + iq * g1
        c2x = 2 * iq * fq0 + ip * g0
        c2y = 2 * iq * fq1 + ip * g1
        det = c1x * c2y - c2x * c1y
        if not abs(det) > 1e-300:
            break
        ip_new = max(ip - (c2y * rx - c2x * ry) / det, 0.0)
        iq_new = max(iq - (c1x * ry - c1y * rx) / det, 0.0)
        ip, iq = ip_new, iq_new
        rx = ip**2 * fp0 + iq**2 * fq0 + (ip * iq) * g0 - u[0]
        ry = ip**2 * fp1 + iq**2 * fq1 + (ip * iq) * g1 - u[1]
        active = np.sqrt(rx * rx + ry * ry) > tol
    rx = ip**2 * fp0 + iq**2 * fq0 + (ip * iq) * g0 - u[0]
    ry = ip**2 * fp1 + iq**2 * fq1 + (ip * iq) * g1 - u[1]
    r1 = np.sqrt(rx * rx + ry * ry)
    if np.isfinite(r1) and r1 < rn0:
        mag[0] = ip
        mag[1] = iq


@numba.njit(cache=True, parallel=True)
def _run_all(  # pragma: no cover - compiled
    n,
    substeps,
    lat,
    dt,
    ref,
    start,
    noise,
    kicks,
    has_kicks,
    ctrl_kind,
    g,
    cs,
    alloc_kind,
    model_coeffs,
    map_geom,
    model_a,
    ab_const,
    i_max,
    quantum,
    plant_kind,
    plant_coeffs,
    plant_geom,
    plant_gain,
    men,
    step,
    mon,
    log_pos,
    log_vel,
    log_meas,
    log_cmd,
    log_cur,
    log_gains,
    log_em,
    res_i,
    out_stop,
):
    bsz = start.shape[0]
    for j in numba.prange(bsz):
        st, code, div = _one_run(
            j,
            n,
            substeps,
            lat,
            dt,
            ref,
            start,
            noise,
            kicks,
            has_kicks,
            ctrl_kind,
            g,
            cs,
            alloc_kind,
            model_coeffs,
            map_geom,
            model_a,
            ab_const,
            i_max,
            quantum,
            plant_kind,
            plant_coeffs,
            plant_geom,
            plant_gain,
            men,
            step,
            mon,
            log_pos,
            log_vel,
            log_meas,
            log_cmd,
            log_cur,
            log_gains,
            log_em,
            res_i,
        )
        out_stop[j, 0] = st
        out_stop[j, 1] = code
        out_stop[j, 2] = div


def run_batch(**kw: object) -> NDArray[np.int64]:
    """Run the compiled kernel (arguments of ``_run_all`` by name); return ``(B, 3)`` ints.

    The columns are, per run: the tick at which the run monitor stopped it (-1: never),
    the stop code (:data:`STOP_CODES`, 0: none) and the first tick with a non-finite
    controller output (-1: none). The logs passed in are filled in place.
    """
    global _compile_s
    bsz = kw["start"].shape[0]  # type: ignore[union-attr]
    out = np.full((bsz, 3), -1, dtype=np.int64)
    t0 = time.perf_counter()
    _run_all(**kw, out_stop=out)
    if _compile_s is None:
        _compile_s = time.perf_counter() - t0
    return out


def compile_seconds() -> float | None:
    """Wall seconds of this process's first kernel call (compiling or loading the cached
    machine code, plus that call's run); None before the first call."""
    return _compile_s


def warm_up() -> float:
    """Compile (or load from the cache) the kernel with a tiny batch; return its wall s."""
    t0 = time.perf_counter()
    from magcarrier.control.controllers import PID
    from magcarrier.control.simulator import System, simulate
    from magcarrier.planning.trajectory import Trajectory

    tr = Trajectory.from_path(np.array([[0.0, 0.0], [1e-4, 0.0]]), speed=1e-3)
    simulate(tr, PID(), System.build("paper"), settle_time=0.0, engine="numba")
    return time.perf_counter() - t0
