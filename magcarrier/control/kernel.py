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
evaluated (numpy: after), polynomials are evaluated by Horner's rule, divisions by constants
are multiplications by their reciprocals, and the meniscus profile uses
``e^{-(w∓p)/ℓc} = e^{-w/ℓc}·e^{±p/ℓc}`` (one exponential per axis instead of two); so
the engines agree to rounding, not bit for bit.

Everything the loop reads and writes is one :class:`KernelArgs` (a named tuple of
arrays and scalars, which numba passes as one argument without copying its arrays).
Random numbers are drawn by the caller (numpy, per-run streams) and passed in, so
both engines consume identical noise. The first call compiles the kernel (10–20 s on
2 cores) and caches the machine code on disk (``cache=True``: ``__pycache__`` beside
this module, or ``NUMBA_CACHE_DIR``); :func:`compile_seconds` reports the time the
first call of this process spent compiling or loading it, and
:func:`magcarrier.control.simulator.warm_up` compiles it ahead of a timed run.
"""

from __future__ import annotations

import sys
import time
from typing import NamedTuple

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
    "KernelArgs",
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

Array = NDArray[np.float64]


class KernelArgs(NamedTuple):
    """The compiled loop's inputs and logs for a batch of ``B`` runs of ``n`` ticks.

    SI units. Per-run arrays are C-ordered with the run on the leading axis, so each
    run's rows are contiguous (the logs are the simulator's run-major storage, filled in
    place). An unused map is a read-only ``(1, 1, 4, 4, 24)`` dummy and an absent log or
    kick array a small zero array, so that every call has one of a few compiled
    signatures.
    """

    # sampling
    n: int  # ticks (camera frames) per run
    substeps: int  # plant sub-steps per tick
    latency: int  # ticks between taking a frame and the controller reading it
    dt: float  # camera period, s
    # the runs
    ref: Array  # (B, n, 2) reference at the ticks, m
    start: Array  # (B, 2) initial positions, m
    noise: Array  # (B, n, 2) measurement noise, m
    kicks: Array  # (B, n, substeps, 2) Brownian displacements, m; (1, 1, 1, 2) if none
    has_kicks: bool  # whether ``kicks`` holds Brownian displacements
    # controller, in physical units (output per m of error)
    ctrl_kind: int  # CTRL_PID, CTRL_NPID or CTRL_ANPID
    gains: Array  # (12, B, 2) kp ki kd w1 w2 w3 v1 v2 v3 gamma1 gamma2 gamma3
    ctrl_scalars: Array  # (11,) tf u_min u_max d_on_meas km tm K gain_min gain_max normed alpha
    # allocation: what the controller believes
    alloc_kind: int  # ALLOC_PAPER, ALLOC_FORCE_CONST or ALLOC_FORCE_MAP
    model_coeffs: Array  # (cells, cells, 4, 4, 24) the model map's bicubic coefficients
    model_geom: Array  # (3,) the model map's half width (m), cells per m, cells per axis
    model_a: float  # the model particle's magnetic coefficient ``a`` (Eq 27)
    ab_const: float  # ``a·b`` of the model, N/A² (ALLOC_FORCE_CONST)
    i_max: float  # drivers' current limit, A
    quantum: float  # drivers' current step, A (0: continuous)
    newton_iterations: int  # Newton steps of the two-coil refinement (ALLOC_FORCE_MAP)
    # plant: the truth
    plant_kind: int  # PLANT_PAPER or PLANT_FULL
    plant_coeffs: Array  # (cells, cells, 4, 4, 24) the true map's coefficients
    plant_geom: Array  # (3,) as model_geom, of the true map
    plant_gain: Array  # (B,) force_scale·a·b (N/A, paper plant) or force_scale·a (full)
    meniscus: Array  # (6,) on (1/0), ℓc (m), half width (m), h0 (m), strength, weight (N)
    step: Array  # (4,) ExactStep's c (N·s/m), lag (s), decay, and the sub-step h (s)
    monitor: Array  # (2,) reservoir half width (m), runaway output limit
    # logs, filled in place
    log_pos: Array  # (B, n, 2) true position, m
    log_vel: Array  # (B, n, 2) true velocity, m/s
    log_meas: Array  # (B, n, 2) measurement the controller used, m
    log_cmd: Array  # (B, n, 2) controller output (A or N)
    log_cur: Array  # (B, n, 4) coil currents (+x, -x, +y, -y), A
    log_gains: Array  # (6, B, n, 2) kp ki kd (before adaptation), kp_eff ki_eff kd_eff
    log_em: Array  # (B, n, 2) A-NPID's model error e_m, m; (1, 1, 2) otherwise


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


# No fast-math flag, not even fused multiply-adds ("contract"): with it, the machine code
# numba compiles in a process and the code it loads from its cache in another rounded
# differently (≈1e-14 relative), so a dask worker and the serial run did not agree bit
# for bit on a fresh checkout. numpy's error model, as in the numpy engine: a division by
# zero gives ±inf or NaN instead of raising (a constant of an unused stage may be zero,
# e.g. the meniscus length of a run without a meniscus).
@numba.njit(cache=True, error_model="numpy")
def _one_run(j, args):  # pragma: no cover - compiled
    """Simulate run ``j`` of the batch ``args`` (:class:`KernelArgs`) over its ``n`` ticks.

    Returns ``(stop tick, stop code, first diverged tick)`` (see :func:`run_batch`). A
    tick runs the numpy engine's stages in its order, each consuming what the one before
    produced in that tick: the camera's frame is taken before the plant moves, the
    controller acts on the (delayed) frame, the allocation turns its command into
    currents held while the plant moves, and the monitor judges the state reached.
    """
    n, substeps, lat, dt = args.n, args.substeps, args.latency, args.dt
    ref, noise, kicks, has_kicks = args.ref, args.noise, args.kicks, args.has_kicks
    g, cs, ctrl_kind = args.gains, args.ctrl_scalars, args.ctrl_kind
    alloc_kind, model_coeffs, plant_coeffs = args.alloc_kind, args.model_coeffs, args.plant_coeffs
    i_max, quantum, plant_kind = args.i_max, args.quantum, args.plant_kind
    # the controller's constants, out of the tick loop
    tf, u_min, u_max, d_meas = cs[0], cs[1], cs[2], cs[3] > 0.5
    km, tm, kgain, gmin, gmax, normed, alpha = cs[4], cs[5], cs[6], cs[7], cs[8], cs[9], cs[10]
    # the derivative's low-pass 1/(T_f s + 1), exact for a held input (T_f = 0: none)
    falpha = 1.0 if tf == 0 else -np.expm1(-dt / tf)
    # on the measurement, D = -k_d·dy_f/dt: no kick when the reference jumps
    sign = -1.0 if d_meas else 1.0
    k2 = kgain**2  # K² of the sensitivity filter σ_p = K²/(T_m s + 1)·e (Eq 31)
    a_tm = np.exp(-dt / tm)  # one tick of the reference model and of σ_p (both lag T_m)
    if normed > 0.5:  # normalised MIT rule: α in σ_p² units, carried to σ_i, σ_d by T_m
        a_p, a_i, a_d = alpha, alpha * tm**2, alpha / tm**2
    else:
        a_p = a_i = a_d = 0.0
    # exact step coefficients, monitor limits, meniscus profile
    c_drag, lag, decay, h = args.step[0], args.step[1], args.step[2], args.step[3]
    mon_hw, mon_max = args.monitor[0], args.monitor[1]
    men = args.meniscus
    men_on = men[0] > 0.5
    men_lc, men_w, men_h0 = men[1], men[2], men[3]
    men_k = -men[4] * men[5]  # -strength · apparent weight
    men_slope = men_h0 / men_lc
    men_ew = np.exp(-men_w / men_lc)
    inv_lc = 1.0 / men_lc
    inv_c = 1.0 / c_drag
    m_hw, m_scale, m_ncell = args.model_geom[0], args.model_geom[1], int(args.model_geom[2])
    p_hw, p_scale, p_ncell = args.plant_geom[0], args.plant_geom[1], int(args.plant_geom[2])
    a2 = 2.0 * args.model_a  # F = a∇|B|² = 2a·JᵀB (Eq 10 with the map's field)
    pg = args.plant_gain[j]
    # scratch arrays: allocated once per run, not per tick
    comb = np.empty((16, 6))
    chp = np.empty(6)
    chq = np.empty(6)
    ring = np.empty((lat + 1, 2))
    frame0 = np.empty(2)
    u = np.empty(2)
    y = np.empty(2)
    mag = np.empty(2)
    # the plant state as scalars (kept in registers over the sub-steps)
    px, py = args.start[j, 0], args.start[j, 1]
    vx = vy = 0.0
    last_x, last_y = px, py
    # controller state per axis: integral, filtered derivative signal, the adapted
    # gains, the reference model y_m and the sensitivities σ_p, σ_i (A-NPID)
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
        # 1. camera: the state is logged as the frame sees it, before this tick's plant
        # steps. Frames go into a ring of lat + 1 slots, so the one taken lat ticks ago
        # is still there (with lat = 0 the slot read is the one just written); until lat
        # frames exist the controller gets the first frame, as in the numpy engine.
        args.log_pos[j, k, 0] = px
        args.log_pos[j, k, 1] = py
        args.log_vel[j, k, 0] = vx
        args.log_vel[j, k, 1] = vy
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
        # 2. controller per axis (magcarrier.control.controllers): Eq 23, the gains plus
        # the non-linear terms τ_ni = v_i·cosh(w_i·e) of Eq 24 (NPID, A-NPID). The
        # linear gains logged are those this tick's output uses, before adaptation.
        bad_any = False
        for ax in range(2):
            args.log_gains[0, j, k, ax] = kp[ax]
            args.log_gains[1, j, k, ax] = ki[ax]
            args.log_gains[2, j, k, ax] = kd[ax]
            r = ref[j, k, ax]
            yy = y[ax]
            e = r - yy
            sig = yy if d_meas else e
            # the filter starts at the first signal: no derivative kick at the start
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
            # clamping anti-windup: the integral is frozen while the output with the new
            # integral would saturate and the error pushes further into saturation
            z_new = integ[ax] + e * dt
            u_try = base + kie * z_new
            wind = (u_try > u_max and e > 0) or (u_try < u_min and e < 0)
            # the output uses the integral before this sample (rectangle rule, causal)
            uu = min(max(base + kie * integ[ax], u_min), u_max)
            if ctrl_kind == CTRL_ANPID:
                # MIT rule (Eq 26, 30-34): e_m = y - y_m; each gain steps by forward
                # Euler along its sensitivity at the start of the tick (σ_p, σ_i and
                # σ_d = (K²e - σ_p)/T_m, the filter's exact derivative) and is projected
                # on [gain_min, gain_max]; the normalised rule divides by α + σ². The
                # model and filters start at the first measurement (no initial e_m).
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
                # then y_m (Eq 29) and σ_p advance exactly over the held tick, and σ_i
                # integrates σ_p's exact path over it: no numerical differentiation
                target = k2 * e
                si[ax] = sio + target * dt + (spo - target) * tm * (1.0 - a_tm)
                sp[ax] = target + (spo - target) * a_tm
                tr = km * r
                ym[ax] = tr + (ymo - tr) * a_tm
                args.log_em[j, k, ax] = em
            if not wind:
                integ[ax] = z_new
            filt[ax] = fnew
            # a diverging controller (e.g. runaway adaptation) commands nothing; the
            # monitor stops the run as a runaway
            if not np.isfinite(uu):
                bad_any = True
                uu = 0.0
            u[ax] = uu
            args.log_gains[3, j, k, ax] = kpe
            args.log_gains[4, j, k, ax] = kie
            args.log_gains[5, j, k, ax] = kde
        started = True
        if bad_any and diverged_at < 0:
            diverged_at = k
        # 3. allocation (magcarrier.control.allocation.allocate): a coil only pulls, so
        # per axis the coil on the command's side is driven (p: +x or -x, q: +y or -y)
        # and its opposite is off. Paper mode: the output is the current. Force modes:
        # I = sqrt(|F|/f) with f the coil's pull per A² along its axis, the constant a·b
        # or, on the model's map at the *measured* position (all the controller knows),
        # 2a·JᵀB of that coil alone; a coil that does not pull there stays off.
        mag[0] = 0.0
        mag[1] = 0.0
        if alloc_kind == ALLOC_PAPER:
            for ax in range(2):
                mag[ax] = abs(u[ax])
        else:
            kp_coil = 0 if u[0] >= 0 else 1
            kq_coil = 2 if u[1] >= 0 else 3
            if alloc_kind == ALLOC_FORCE_CONST:
                per0 = args.ab_const
                per1 = args.ab_const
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
            # with both axes driven the two coils' fields add before squaring, and the
            # cross term is as large as the single-coil ones: Newton on the exact force
            if alloc_kind == ALLOC_FORCE_MAP and u[0] != 0 and u[1] != 0:
                _refine(u, mag, chp, chq, a2, args.newton_iterations)
        # the drivers' limit, the coil of the command's sign, the drivers' current steps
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
            args.log_meas[j, k, ax] = y[ax]
            args.log_cmd[j, k, ax] = u[ax]
        args.log_cur[j, k, 0] = c0
        args.log_cur[j, k, 1] = c1
        args.log_cur[j, k, 2] = c2
        args.log_cur[j, k, 3] = c3
        # 4. plant sub-steps: the currents are held over the frame (the drivers are set
        # once per frame) and the force is evaluated at the true position at the start
        # of each sub-step and held over it. Paper plant (Eq 27-28): per axis
        # F = force_scale·a·b·(I+ - I-). Full plant: F = force_scale·a∇|B|²
        # with B = Σ_k I_k B_k; the field is linear in the held currents, so the coils'
        # bicubic coefficients are superposed once per cell visited in this frame and a
        # sub-step evaluates one 6-channel polynomial instead of one per coil.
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
                # ∇|B|² = 2 Σ_c B_c ∂B_c/∂x_j, channels (B_x, B_y, ∂xB_x, ∂yB_x, ∂xB_y, ∂yB_y)
                f0 = pg * (2.0 * (m0 * m2 + m1 * m4))
                f1 = pg * (2.0 * (m0 * m3 + m1 * m5))
            # the meniscus pulls down its slope, -strength·W·∇h/sqrt(1 + |∇h|²), with
            # h = h0·Σ_axes (e^{-(w-p)/ℓc} + e^{-(w+p)/ℓc}) (Meniscus.force); it is held
            # over the sub-step like the coil force.
            # e^{-(w∓p)/ℓc} = e^{-w/ℓc}·e^{±p/ℓc}: one exp per axis instead of two
            if men_on:
                e0 = np.exp(px * inv_lc)
                e1 = np.exp(py * inv_lc)
                g0 = men_slope * (men_ew * e0 - men_ew * (1.0 / e0))
                g1 = men_slope * (men_ew * e1 - men_ew * (1.0 / e1))
                kn = men_k / np.sqrt(1.0 + (g0 * g0 + g1 * g1))
                f0 += kn * g0
                f1 += kn * g1
            # exact step of m·dv/dt = F - c·v for the held force (Eq 13, ExactStep):
            # v∞ = F/c, x += v∞·h + (v - v∞)·T(1 - e^{-h/T}), v = v∞ + (v - v∞)·e^{-h/T}
            v_inf = f0 * inv_c
            dv = vx - v_inf
            px = px + v_inf * h + dv * lag
            vx = v_inf + dv * decay
            v_inf = f1 * inv_c
            dv = vy - v_inf
            py = py + v_inf * h + dv * lag
            vy = v_inf + dv * decay
            # Brownian motion as the overdamped displacement sqrt(2Dh)·ξ on the position
            # only (drawn by the caller): valid as m/c ≪ h, the thermal velocity relaxes
            # within a sub-step and carries nothing to the next one
            if has_kicks:
                px += kicks[j, k, s, 0]
                py += kicks[j, k, s, 1]
        # 5. run monitor (RunMonitor.check) on the state the tick reached, in its order:
        # non-finite state, outside the reservoir, controller run away (non-finite output
        # now or before, or beyond the runaway limit). A stopped run is still stepped,
        # as the numpy engine steps the whole batch, but put back where it was last valid
        # with zero velocity after every tick; the simulator's RunMonitor.fill overwrites
        # the ticks after the one at which every run of the batch had stopped.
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
    for _ in range(iterations):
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
def _run_all(args, out_stop):  # pragma: no cover - compiled
    """Every run of the batch on numba's threads; ``out_stop`` (B, 3) receives the stops.

    The runs share nothing but read-only inputs (each writes only its own log rows), so
    a run's result does not depend on the thread or the batch it is computed in.
    """
    for j in numba.prange(args.start.shape[0]):
        # the index as int64: numba types it so when it types this function and as uint64
        # inside the parallel loop it outlines, and would compile _one_run for both
        st, code, div = _one_run(np.int64(j), args)
        out_stop[j, 0] = st
        out_stop[j, 1] = code
        out_stop[j, 2] = div


def run_batch(args: KernelArgs) -> NDArray[np.int64]:
    """Run the compiled kernel on ``args``; return ``(B, 3)`` ints.

    The columns are, per run: the tick at which the run monitor stopped it (-1: never),
    the stop code (:data:`STOP_CODES`, 0: none) and the first tick with a non-finite
    controller output (-1: none). The logs of ``args`` are filled in place.
    """
    global _compile_s
    out = np.full((args.start.shape[0], 3), -1, dtype=np.int64)
    if not _run_all.signatures and not machine_code_cached():
        # numba compiles for 10-20 s on a first run (2 cores); say so instead of sitting silent
        print(COMPILE_NOTICE, file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    _run_all(args, out)
    if _compile_s is None:
        _compile_s = time.perf_counter() - t0
    return out


COMPILE_NOTICE = (
    "magcarrier: compiling the simulation kernel (first run only, about 10-20 s; "
    "later runs load it from the cache)"
)
"""The one line :func:`run_batch` prints on stderr before it compiles the kernel."""


def machine_code_cached() -> bool:
    """Whether numba's on-disk cache holds the kernel compiled from this source.

    numba's cache index is keyed on the source file's stamp, so an index that loads
    empty means the machine code is missing or stale and the next call compiles.

    Returns
    -------
    bool
        False also when the cache cannot be read (the notice is then shown).
    """
    try:
        return bool(_run_all._cache._cache_file._load_index())
    except Exception:  # numba's cache internals differ between versions: assume absent
        return False


def compile_seconds() -> float | None:
    """Wall seconds of this process's first kernel call (compiling or loading the cached
    machine code, plus that call's run); None before the first call."""
    return _compile_s
