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

What the kernel evaluates less often than the numpy path, with the same value: the
currents are held over a frame, so the superposed field's bicubic coefficients
``Σ_k I_k c_k`` (only the coils with a non-zero current) are formed once per frame and
cell, and each plant sub-step evaluates that one polynomial (6 channels) instead of
one per coil; the allocation evaluates only the two coils the command's signs select.
Where it rounds differently: coefficients are superposed before the polynomial is
evaluated (numpy: after), polynomials are evaluated by Horner's rule, multiply-adds may
be fused (``fastmath={"contract"}``, no other fast-math licence), divisions by constants
are multiplications by their reciprocals, and the meniscus profile uses
``e^{-(w∓p)/ℓc} = e^{-w/ℓc}·e^{±p/ℓc}`` (one exponential per axis instead of two); so
the engines agree to rounding, not bit for bit.

Random numbers are drawn by the caller (numpy, per-run streams) and passed in, so
both engines consume identical noise. The first call compiles the kernel (tens of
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


@numba.njit(cache=True, inline="always")
def _horner(c, ch, ux, uy):  # pragma: no cover - compiled
    """Channel ``ch`` of the bicubic rows ``c`` (16, 6) at ``(ux, uy)``, by Horner:
    ``Σ_a ux^a Σ_b uy^b c[4a + b, ch]`` (short dependency chains)."""
    q0 = c[0, ch] + uy * (c[1, ch] + uy * (c[2, ch] + uy * c[3, ch]))
    q1 = c[4, ch] + uy * (c[5, ch] + uy * (c[6, ch] + uy * c[7, ch]))
    q2 = c[8, ch] + uy * (c[9, ch] + uy * (c[10, ch] + uy * c[11, ch]))
    q3 = c[12, ch] + uy * (c[13, ch] + uy * (c[14, ch] + uy * c[15, ch]))
    return q0 + ux * (q1 + ux * (q2 + ux * q3))


@numba.njit(cache=True, inline="always")
def _coil_channels(coeffs, cx, cy, ux, uy, k, out):  # pragma: no cover - compiled
    """The 6 channels of coil ``k`` at ``(ux, uy)`` in cell ``(cx, cy)`` into ``out`` (6,):
    ``Σ_a ux^a Σ_b uy^b coeffs[cx, cy, a, b, 6k + ch]``, by Horner.

    The polynomial of :func:`_horner`, indexed into the 5-d array directly: calling
    ``_horner`` on the cell's ``(16, 24)`` reshaped view instead gives the same numbers
    but cost 14 % of the batch's CPU time (measured: 17,800 against 20,500 simulated s
    per CPU s, batch 1,024), so it is written out here."""
    for ch in range(6):
        i = 6 * k + ch
        q0 = coeffs[cx, cy, 0, 0, i] + uy * (
            coeffs[cx, cy, 0, 1, i] + uy * (coeffs[cx, cy, 0, 2, i] + uy * coeffs[cx, cy, 0, 3, i])
        )
        q1 = coeffs[cx, cy, 1, 0, i] + uy * (
            coeffs[cx, cy, 1, 1, i] + uy * (coeffs[cx, cy, 1, 2, i] + uy * coeffs[cx, cy, 1, 3, i])
        )
        q2 = coeffs[cx, cy, 2, 0, i] + uy * (
            coeffs[cx, cy, 2, 1, i] + uy * (coeffs[cx, cy, 2, 2, i] + uy * coeffs[cx, cy, 2, 3, i])
        )
        q3 = coeffs[cx, cy, 3, 0, i] + uy * (
            coeffs[cx, cy, 3, 1, i] + uy * (coeffs[cx, cy, 3, 2, i] + uy * coeffs[cx, cy, 3, 3, i])
        )
        out[ch] = q0 + ux * (q1 + ux * (q2 + ux * q3))


@numba.njit(cache=True, inline="always")
def _superpose(coeffs, cx, cy, c0, c1, c2, c3, comb):  # pragma: no cover - compiled
    """``comb[4a + b, ch] = Σ_k I_k coeffs[cx, cy, a, b, 6k + ch]`` over the coils with
    a non-zero current: the superposed field's bicubic coefficients in one cell."""
    for a in range(4):
        for b in range(4):
            r = 4 * a + b
            for ch in range(6):
                comb[r, ch] = 0.0
            if c0 != 0.0:
                for ch in range(6):
                    comb[r, ch] += c0 * coeffs[cx, cy, a, b, ch]
            if c1 != 0.0:
                for ch in range(6):
                    comb[r, ch] += c1 * coeffs[cx, cy, a, b, 6 + ch]
            if c2 != 0.0:
                for ch in range(6):
                    comb[r, ch] += c2 * coeffs[cx, cy, a, b, 12 + ch]
            if c3 != 0.0:
                for ch in range(6):
                    comb[r, ch] += c3 * coeffs[cx, cy, a, b, 18 + ch]


@numba.njit(cache=True, fastmath={"contract"})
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
    men_on = men[0] > 0.5
    men_lc, men_w, men_h0 = men[1], men[2], men[3]
    men_k = -men[4] * men[5]  # -strength · apparent weight
    men_slope = men_h0 / men_lc
    men_ew = np.exp(-men_w / men_lc)
    inv_lc = 1.0 / men_lc
    inv_c = 1.0 / c_drag
    m_hw, m_scale, m_ncell = map_geom[0], map_geom[1], int(map_geom[2])
    p_hw, p_scale, p_ncell = plant_geom[0], plant_geom[1], int(plant_geom[2])
    a2 = 2.0 * model_a
    pg = plant_gain[j]
    comb = np.empty((16, 6))
    chp = np.empty(6)
    chq = np.empty(6)
    ring = np.empty((lat + 1, 2))
    frame0 = np.empty(2)
    u = np.empty(2)
    y = np.empty(2)
    mag = np.empty(2)
    # the plant state as scalars (kept in registers over the sub-steps)
    px, py = start[j, 0], start[j, 1]
    vx = vy = 0.0
    last_x, last_y = px, py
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
        log_pos[j, k, 0] = px
        log_pos[j, k, 1] = py
        log_vel[j, k, 0] = vx
        log_vel[j, k, 1] = vy
        fx = px + noise[j, k, 0]
        fy = py + noise[j, k, 1]
        slot = k % (lat + 1)
        ring[slot, 0] = fx
        ring[slot, 1] = fy
        if k == 0:
            frame0[0] = fx
            frame0[1] = fy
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
        mag[0] = 0.0
        mag[1] = 0.0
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
        m0c = min(mag[0], i_max)
        m1c = min(mag[1], i_max)
        c0 = m0c if u[0] > 0 else 0.0
        c1 = m0c if u[0] < 0 else 0.0
        c2 = m1c if u[1] > 0 else 0.0
        c3 = m1c if u[1] < 0 else 0.0
        if quantum > 0:
            c0 = np.rint(c0 / quantum) * quantum
            c1 = np.rint(c1 / quantum) * quantum
            c2 = np.rint(c2 / quantum) * quantum
            c3 = np.rint(c3 / quantum) * quantum
        for ax in range(2):
            log_meas[j, k, ax] = y[ax]
            log_cmd[j, k, ax] = u[ax]
        log_cur[j, k, 0] = c0
        log_cur[j, k, 1] = c1
        log_cur[j, k, 2] = c2
        log_cur[j, k, 3] = c3
        # 4. plant sub-steps (the currents are held: the superposed field's coefficients
        # are formed once per cell visited in this frame)
        pcx = pcy = -1
        for s in range(substeps):
            if plant_kind == PLANT_PAPER:
                f0 = pg * (c0 - c1)
                f1 = pg * (c2 - c3)
            else:
                cx, ux = _cell(px, p_hw, p_scale, p_ncell)
                cy, uy = _cell(py, p_hw, p_scale, p_ncell)
                if cx != pcx or cy != pcy:
                    _superpose(plant_coeffs, cx, cy, c0, c1, c2, c3, comb)
                    pcx, pcy = cx, cy
                m0 = _horner(comb, 0, ux, uy)
                m1 = _horner(comb, 1, ux, uy)
                m2 = _horner(comb, 2, ux, uy)
                m3 = _horner(comb, 3, ux, uy)
                m4 = _horner(comb, 4, ux, uy)
                m5 = _horner(comb, 5, ux, uy)
                f0 = pg * (2.0 * (m0 * m2 + m1 * m4))
                f1 = pg * (2.0 * (m0 * m3 + m1 * m5))
            if men_on:  # e^{-(w∓p)/ℓc} = e^{-w/ℓc}·e^{±p/ℓc}: one exp per axis
                e0 = np.exp(px * inv_lc)
                e1 = np.exp(py * inv_lc)
                g0 = men_slope * (men_ew * e0 - men_ew * (1.0 / e0))
                g1 = men_slope * (men_ew * e1 - men_ew * (1.0 / e1))
                kn = men_k / np.sqrt(1.0 + (g0 * g0 + g1 * g1))
                f0 += kn * g0
                f1 += kn * g1
            v_inf = f0 * inv_c
            dv = vx - v_inf
            px = px + v_inf * h + dv * lag
            vx = v_inf + dv * decay
            v_inf = f1 * inv_c
            dv = vy - v_inf
            py = py + v_inf * h + dv * lag
            vy = v_inf + dv * decay
            if has_kicks:
                px += kicks[j, k, s, 0]
                py += kicks[j, k, s, 1]
        # 5. run monitor (magcarrier.control.run_limits.RunMonitor.check)
        if stop_tick < 0:
            finite = np.isfinite(px) and np.isfinite(py) and np.isfinite(vx) and np.isfinite(vy)
            if not finite:
                stop_code = 1
            elif abs(px) > mon_hw or abs(py) > mon_hw:
                stop_code = 2
            elif bad_any or diverged_at >= 0 or max(abs(u[0]), abs(u[1])) > mon_max:
                stop_code = 3
            if stop_code > 0:
                stop_tick = k
            else:
                last_x = px
                last_y = py
        if stop_tick >= 0:
            px, py = last_x, last_y
            vx = vy = 0.0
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
