"""A closed loop's tracking as a first-order lag: the model, its fit, its ISE, the start
transient and how a measure scales with the reference speed.

A particle that trails its reference ``r`` like ``τ·dp/dt = r − p`` (per axis) is
summarised by one time constant ``τ`` (the closed-loop rate ``1/τ``):

* :func:`lag_response` — the model's exact response to a reference sampled on a uniform
  grid (linear between ticks);
* :func:`fit_lag` — ``τ`` fitted to a measured run by least squares
  (:func:`scipy.optimize.least_squares`, in ``log τ`` within :data:`TAU_RANGE`), with the
  share of the tracking error's energy the model explains (:class:`LagFit`);
* :func:`lag_ise` and :func:`implied_tau` — the ISE a lag ``τ`` gives on a reference, and
  the ``τ`` that gives a stated ISE (a root of the one against the other);
* :func:`start_transient` — how long the tracking error takes to settle after the start;
* :func:`speed_exponent` — the power law of a measure (an ISE, a ``τ``) against speed.

Examples
--------
>>> import numpy as np
>>> t = np.linspace(0.0, 10.0, 301)
>>> ref = np.column_stack([50e-6 * t, np.zeros_like(t)])
>>> pos = lag_response(t, ref, ref[0], 0.8)
>>> round(fit_lag(t, ref, pos).tau, 3)
0.8
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq, least_squares
from scipy.signal import lfilter

from magcarrier.control.metrics import M_TO_UM
from magcarrier.validation import require_positive

__all__ = [
    "TAU_RANGE",
    "LagFit",
    "fit_lag",
    "implied_tau",
    "lag_ise",
    "lag_response",
    "speed_exponent",
    "start_transient",
]

TAU_RANGE = (1e-3, 100.0)
"""Bounds of a fitted or implied ``τ``, s (1 ms to 100 s)."""


def lag_response(t: NDArray, ref: NDArray, p0: NDArray, tau: float) -> NDArray:
    """Exact response of ``τ·dp/dt = r − p`` to ``r`` linear between uniform ticks.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniform times, s (n >= 2).
    ref : ndarray, shape (n, d)
        Reference, m.
    p0 : ndarray, shape (d,)
        Position at ``t[0]``, m.
    tau : float
        Time constant, s (> 0).

    Returns
    -------
    ndarray, shape (n, d)
        The lagged position, m.
    """
    tau = require_positive("tau", tau)
    h = float(t[1] - t[0])
    a = np.exp(-h / tau)
    b = tau * (1.0 - a) / h
    # p[k+1] = a p[k] + (1 - a) r[k] + (1 - b)(r[k+1] - r[k]) (first-order hold, exact)
    y = lfilter([1.0 - b, b - a], [1.0, -a], ref - ref[0], axis=0)
    return y + ref[0] + (np.asarray(p0) - ref[0]) * a ** np.arange(len(t))[:, None]


@dataclass(frozen=True)
class LagFit:
    """A first-order lag fitted to one run.

    Attributes
    ----------
    tau : float
        Time constant, s (closed-loop rate ``1/τ``).
    tau_ci : tuple of float
        95 % interval of ``τ`` from the fit's Jacobian, s (residuals are correlated
        frame to frame, so it is optimistic).
    explained : float
        ``1 − Σ(p̂ − p)² / Σ(r − p)²``: share of the tracking error's energy the model
        explains (1: the error is the lag; ≤ 0: the lag explains nothing).
    resid_rms : float
        RMS per axis of ``p̂ − p``, m.
    at_bound : bool
        ``τ`` ended on the fit's bound (1 ms or 100 s).
    """

    tau: float
    tau_ci: tuple[float, float]
    explained: float
    resid_rms: float
    at_bound: bool


def fit_lag(t: NDArray, ref: NDArray, pos: NDArray) -> LagFit:
    """Fit ``τ`` of ``τ·dp/dt = r − p`` (both axes, from the measured start) to a run.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniform times, s.
    ref, pos : ndarray, shape (n, 2)
        Reference and measured position, m.

    Returns
    -------
    LagFit
    """
    # fitted in log τ: τ spans five decades and stays positive, and the standard error
    # below is of log τ, so its interval is a factor either side
    lo, hi = np.log(TAU_RANGE[0]), np.log(TAU_RANGE[1])
    p0 = pos[0]

    def resid(th: NDArray) -> NDArray:  # µm, so that the solver's tolerances apply
        return (lag_response(t, ref, p0, float(np.exp(th[0]))) - pos).ravel() * M_TO_UM

    # a τ much longer than the run leaves p ≈ p0 whatever τ is: the cost is flat there and a
    # local solver started in it stalls, so the best of a coarse grid picks the basin first
    start = np.log([0.03, 0.3, 3.0, 30.0])
    best = min(start, key=lambda s: float(np.sum(resid(np.array([s])) ** 2)))
    sol = least_squares(resid, [best], bounds=([lo], [hi]), x_scale=1.0)
    tau = float(np.exp(sol.x[0]))
    n = sol.fun.size
    s2 = float(np.sum(sol.fun**2)) / max(n - 1, 1)
    jtj = float(sol.jac[:, 0] @ sol.jac[:, 0])
    sd = np.sqrt(s2 / jtj) if jtj > 0 else np.inf
    err = float(np.sum((ref - pos) ** 2)) * M_TO_UM**2
    explained = 1.0 - float(np.sum(sol.fun**2)) / err if err > 0 else 0.0
    # an unidentified τ (sd = inf) gets a finite, plainly uninformative interval
    # (1 µs to 10⁴ s), not an overflow
    return LagFit(
        tau=tau,
        tau_ci=(
            float(np.exp(max(sol.x[0] - 1.96 * sd, 2 * lo))),
            float(np.exp(min(sol.x[0] + 1.96 * sd, 2 * hi))),
        ),
        explained=explained,
        resid_rms=float(np.sqrt(np.mean(sol.fun**2))) / M_TO_UM,
        at_bound=bool(min(abs(sol.x[0] - lo), abs(sol.x[0] - hi)) < 1e-3),
    )


def lag_ise(t: NDArray, ref: NDArray, tau: float) -> NDArray:
    """ISE per axis of a first-order lag ``τ`` that starts on the reference.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniform times, s.
    ref : ndarray, shape (n, d)
        Reference, m.
    tau : float
        Time constant, s (> 0).

    Returns
    -------
    ndarray, shape (d,)
        ``Σ (r − p)² h`` per axis, m²·s.
    """
    p = lag_response(t, ref, ref[0], tau)
    return np.sum((ref - p) ** 2, axis=0) * float(t[1] - t[0])


def implied_tau(t: NDArray, ref: NDArray, target: float, axis: int | None) -> float:
    """The ``τ`` whose lag ISE on ``ref`` (one axis, or their sum) equals ``target``.

    Parameters
    ----------
    t, ref : ndarray
        Uniform times, shape (n,), s, and the reference, shape (n, d), m (as for
        :func:`lag_ise`).
    target : float
        The ISE to match, m²·s (> 0).
    axis : int or None
        The axis of ``ref`` whose ISE is matched; None: the sum over the axes.

    Returns
    -------
    float
        ``τ``, s; NaN when no ``τ`` in :data:`TAU_RANGE` gives ``target``.
    """

    def f(lt: float) -> float:
        e = lag_ise(t, ref, float(np.exp(lt)))
        return float(np.log((e.sum() if axis is None else e[axis]) / target))

    # on a reference that moves one way a slower lag trails further, so the lag's ISE rises
    # with τ: a sign change across the τ range brackets the one root (else: out of range)
    lo, hi = np.log(TAU_RANGE[0]), np.log(TAU_RANGE[1])
    flo, fhi = f(lo), f(hi)
    if not (np.isfinite(flo) and np.isfinite(fhi)) or flo * fhi > 0:
        return float("nan")
    return float(np.exp(brentq(f, lo, hi, xtol=1e-6)))


def start_transient(
    t: NDArray, err: NDArray, moving: NDArray, *, settle_factor: float = 3.0, smooth_s: float = 0.5
) -> float:
    """End of the start transient, s after ``t[0]``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniform times, s.
    err : ndarray, shape (n,)
        Tracking error magnitude, m.
    moving : ndarray of bool, shape (n,)
        Frames while the reference moves.
    settle_factor : float
        Band: this many times the error's median over the second half of the motion.
    smooth_s : float
        Moving-average window of the error, s.

    Returns
    -------
    float
        Time from the start until the smoothed error first returns into the band after
        leaving it in the first quarter of the motion (0 if it does not leave it there).
    """
    h = float(t[1] - t[0])
    w = max(1, round(smooth_s / h))
    sm = np.convolve(err, np.ones(w) / w, mode="same")
    idx = np.flatnonzero(moving)
    if idx.size < 4:
        return 0.0
    level = settle_factor * float(np.median(err[idx[idx.size // 2 :]]))
    early = idx[idx.size // 4]
    out = np.flatnonzero(sm[: early + 1] > level)
    if out.size == 0:
        return 0.0
    back = np.flatnonzero(sm[out[0] :] <= level)
    k = int(out[0] + back[0]) if back.size else len(t) - 1
    return float(t[min(k, len(t) - 1)] - t[0])


def speed_exponent(speeds: Sequence[float], values: Sequence[float]) -> float | None:
    """Power-law exponent ``n`` of ``values ∝ speed^n`` (least squares in log-log).

    Parameters
    ----------
    speeds : sequence of float
        Reference speeds, m/s.
    values : sequence of float
        One positive value per speed (e.g. an ISE or a τ); non-finite or non-positive
        pairs are left out.

    Returns
    -------
    float or None
        ``n``; None with fewer than two distinct speeds.
    """
    v, y = np.asarray(speeds, dtype=float), np.asarray(values, dtype=float)
    ok = np.isfinite(v) & np.isfinite(y) & (v > 0) & (y > 0)
    if len(np.unique(np.round(v[ok], 9))) < 2:
        return None
    return float(np.polyfit(np.log(v[ok]), np.log(y[ok]), 1)[0])
