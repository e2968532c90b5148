"""How a loop's ISE scales with the reference speed: square-law against linear actuation.

The engine of the Fig 13 mechanism study (:mod:`magcarrier.experiments.fig13_mechanism`,
whose docstring derives the loop equations):

* :func:`counterfactual_runs` — a proportional loop whose coils pull with a force ∝
  current² and one whose force is ∝ its output (the allocation's ``"paper"`` and
  ``"force"`` modes), on a planned path at several speeds and noise seeds, with the total
  and fixed-duration ISEs and the exponents the loop equations predict;
* :func:`speed_exponents` — the per-seed log-log exponent of a measure against the speed,
  their mean and a BCa bootstrap interval over the seeds (:class:`Exponent`);
* :func:`power_law_trend` — the power law of a few measured per-axis ISEs against the speed
  with its regression interval, pairwise exponents and scatter (:class:`PaperTrend`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from magcarrier.analysis.lag import implied_tau, lag_ise, speed_exponent
from magcarrier.analysis.statistics import CONFIDENCE, check_confidence, paired_difference
from magcarrier.control.disturbances import Mismatch
from magcarrier.control.metrics import M2_TO_MM2, ise
from magcarrier.validation import require

__all__ = [
    "ACTUATIONS",
    "MEASURES",
    "Counterfactual",
    "Exponent",
    "PaperTrend",
    "counterfactual_runs",
    "power_law_trend",
    "speed_exponents",
]

ACTUATIONS = ("square", "linear")
"""The two loops: force ∝ current² (the coils) and force ∝ the output (linearised)."""

MEASURES = ("total", "fixed")
"""The two ISEs: over the run (duration ``L/v``) and scaled to a fixed duration ``T0``."""


@dataclass(frozen=True)
class Exponent:
    """A power law ``ISE ∝ v^n`` over the seeds, beside its analytic prediction.

    Parameters
    ----------
    value : float
        Mean over the seeds of each seed's log-log least-squares exponent.
    lo, hi : float
        Its bootstrap interval over the seeds.
    degenerate : bool
        Every seed gave the same exponent (a zero-width interval, no evidence of spread).
    per_seed : ndarray, shape (K,)
        Each seed's exponent.
    predicted : float
        The exponent the loop equations predict on this path (module docstring).
    """

    value: float
    lo: float
    hi: float
    degenerate: bool
    per_seed: NDArray[np.float64]
    predicted: float

    @property
    def contains_prediction(self) -> bool:
        """The interval holds the prediction."""
        return bool(self.lo <= self.predicted <= self.hi)


@dataclass(frozen=True)
class PaperTrend:
    """Per-axis ISEs against the speed and their power law (SI): the paper's Fig 13 in the study.

    Parameters
    ----------
    speeds : ndarray, shape (n,)
        Its speeds, m/s, increasing.
    ise : ndarray, shape (n, 2)
        ISE x, y, m²·s.
    exponent : float
        Log-log least-squares exponent of ISE x + y.
    lo, hi : float
        Its interval (Student t on ``n − 2`` degrees of freedom).
    pairwise : ndarray, shape (n − 1,)
        ``log(ISE ratio) / log(speed ratio)`` of ISE x + y between neighbouring speeds.
    pairwise_axis : ndarray, shape (n − 1, 2)
        The same per axis.
    rising : ndarray of bool, shape (2,)
        Each axis's ISE rises from each speed to the next.
    scatter : float
        The per-axis ISEs' scatter about their own power-law fits: ``exp(s) − 1`` with
        ``s`` the residual standard deviation of ``log ISE`` (pooled over the axes), a
        fraction.
    confidence : float
        Level of ``lo``, ``hi``.
    """

    speeds: NDArray[np.float64]
    ise: NDArray[np.float64]
    exponent: float
    lo: float
    hi: float
    pairwise: NDArray[np.float64]
    pairwise_axis: NDArray[np.float64]
    rising: NDArray[np.bool_]
    scatter: float
    confidence: float

    @property
    def total(self) -> NDArray[np.float64]:
        """ISE x + y, m²·s, shape (n,)."""
        return self.ise.sum(axis=1)


def power_law_trend(
    values: Mapping[float, tuple[float, float]], confidence: float = CONFIDENCE
) -> PaperTrend:
    """The power-law trend of per-axis ISEs measured at several speeds.

    Parameters
    ----------
    values : mapping of float to (float, float)
        Speed (m/s) → ISE (x, y) in mm²·s (the paper's:
        :data:`magcarrier.paper.FIG13_PAPER_ISE`).
    confidence : float
        Level of the exponent's interval.

    Returns
    -------
    PaperTrend

    Raises
    ------
    ParameterError
        With fewer than 3 speeds (no interval on 1 degree of freedom less).
    """
    from scipy import stats

    confidence = check_confidence(confidence)
    items = sorted(values.items())
    require(len(items) >= 3, "values", values, "ISEs at 3 or more speeds")
    v = np.array([s for s, _ in items])
    xy = np.array([p for _, p in items], dtype=float) / M2_TO_MM2
    lv = np.log(v)
    fit = stats.linregress(lv, np.log(xy.sum(axis=1)))
    dof = len(v) - 2
    half = float(stats.t.ppf(0.5 + confidence / 2, dof)) * fit.stderr
    dlv = np.diff(lv)
    pair_axis = np.diff(np.log(xy), axis=0) / dlv[:, None]
    # residuals of a power law per axis, pooled: the run-to-run scatter of the paper's runs
    res = [np.log(xy[:, k]) - np.polyval(np.polyfit(lv, np.log(xy[:, k]), 1), lv) for k in (0, 1)]
    s = float(np.sqrt(sum(float(np.sum(r**2)) for r in res) / (2 * dof)))
    return PaperTrend(
        speeds=v,
        ise=xy,
        exponent=float(fit.slope),
        lo=float(fit.slope - half),
        hi=float(fit.slope + half),
        pairwise=np.diff(np.log(xy.sum(axis=1))) / dlv,
        pairwise_axis=pair_axis,
        rising=np.all(np.diff(xy, axis=0) > 0, axis=0),
        scatter=float(np.expm1(s)),
        confidence=confidence,
    )


def speed_exponents(
    speeds: NDArray, values: NDArray, predicted: NDArray, confidence: float
) -> Exponent:
    """Exponent of ``values`` against ``speeds`` per seed, their mean and interval.

    Parameters
    ----------
    speeds : ndarray, shape (S,)
        Speeds, m/s.
    values : ndarray, shape (S, K)
        A measure (an ISE) per speed and seed.
    predicted : ndarray, shape (S,)
        The measure the loop equations predict per speed.
    confidence : float
        Level of the bootstrap interval over the seeds.

    Returns
    -------
    Exponent
    """
    per = np.array([speed_exponent(speeds, values[:, k]) for k in range(values.shape[1])])
    d = paired_difference(per, np.zeros_like(per), confidence=confidence)
    # a constant prediction (the square law's) fits a slope of round-off size: read it as 0
    pred = round(float(speed_exponent(speeds, predicted)), 12) + 0.0
    return Exponent(d.mean, d.lo, d.hi, d.degenerate, per, pred)


@dataclass(frozen=True, eq=False)
class Counterfactual:
    """Both loops' runs at every speed and seed, and their exponents (SI).

    Attributes
    ----------
    speeds, durations : ndarray, shape (S,)
        Speeds, m/s, and the reference's duration ``L/v``, s.
    path_length : float
        ``L``, m: the planned path's length (the reference lasts ``L/v``).
    tau_linear : float
        The linear loop's lag, s: ``c/(ratio·k_f)`` with ``force_gain`` = ``k_f`` (N/m) and
        ``ratio`` the true force over the modelled one.
    ise : dict of str to ndarray, shape (S, K, 2)
        Per loop (:data:`ACTUATIONS`): total ISE per speed, seed and axis, m²·s.
    predicted : dict of str to ndarray, shape (S,)
        Per loop: the total ISE x + y the loop equations predict, m²·s.
    exponents : dict of (str, str) to Exponent
        Per (loop, :data:`MEASURES`).
    error_over_length : float
        RMS error of the square-law loop at the matching speed over ``L``.
    """

    speeds: NDArray[np.float64]
    durations: NDArray[np.float64]
    path_length: float
    tau_linear: float
    force_gain: float
    ise: dict[str, NDArray[np.float64]]
    predicted: dict[str, NDArray[np.float64]]
    exponents: dict[tuple[str, str], Exponent]
    error_over_length: float


def counterfactual_runs(
    path: NDArray,
    speeds: Sequence[float],
    *,
    seeds: int,
    kp: float,
    tf: float,
    u_max: float,
    mismatch: Mismatch,
    noise_std: float,
    brownian: bool,
    match_speed: float,
    fixed_duration: float,
    confidence: float = CONFIDENCE,
) -> Counterfactual:
    """Run the square-law and the linear P loop along ``path`` at every speed and seed.

    Both loops act on the four-coil model at the physical core factor with ``mismatch``
    (one batch per loop, the same noise seeds at every speed); the linear loop's gain makes
    its total ISE equal the square-law loop's at ``match_speed`` (module docstring).

    Parameters
    ----------
    path : ndarray, shape (n, 2)
        Planned path, m.
    speeds : sequence of float
        Average reference speeds, m/s.
    seeds : int
        Noise seeds per speed and loop.
    kp, tf, u_max : float
        The square-law loop's P gain (A/m), derivative filter (s) and current limit (A).
    mismatch : Mismatch
        The true plant against the controller's model.
    noise_std : float
        Camera position noise per axis, m.
    brownian : bool
        Brownian motion of the particle.
    match_speed : float
        One of ``speeds``, m/s.
    fixed_duration : float
        ``T0`` of the fixed-duration ISE, s.
    confidence : float
        Level of the exponents' intervals.

    Returns
    -------
    Counterfactual
    """
    from magcarrier.control.controllers import PID
    from magcarrier.control.disturbances import Disturbances
    from magcarrier.control.simulator import System, physical_core_factor, simulate
    from magcarrier.planning.trajectory import Trajectory, arc_length

    speeds = np.asarray(speeds, dtype=float)
    trajs = [Trajectory.from_path(path, speed=v) for v in speeds]
    n_s, n_k = len(trajs), seeds
    batch = [tr for tr in trajs for _ in range(n_k)]
    # the same seed at every speed: each seed's exponent is fitted on common noise streams
    seed_list = [k for _ in trajs for k in range(n_k)]
    dist = Disturbances(noise_std=noise_std, brownian=brownian)

    def ise_of(controller: PID, system: System) -> NDArray[np.float64]:
        # settle_time 0: each run's ISE is over its reference's duration L/v
        res = simulate(
            batch, controller, system, disturbances=dist, seed=seed_list, settle_time=0.0
        )
        return ise(res.t, res.ref, res.pos, res.t_end).reshape(n_s, n_k, 2)

    cf = physical_core_factor()
    square = System.build("full", "paper", core_factor=cf, mismatch=mismatch)
    ise_sq = ise_of(PID(kp=kp, tf=tf, u_min=-u_max, u_max=u_max), square)
    j = int(np.argmin(np.abs(speeds - match_speed)))
    tm = trajs[j]
    tau = implied_tau(tm.t, tm.pos, float(ise_sq[j].sum(axis=-1).mean()), axis=None)
    linear = System.build("full", "force", core_factor=cf, mismatch=mismatch)
    # the allocation makes the *modelled* force equal the output; the true one is this
    # factor of it (susceptibility and core-factor errors), so the lag is c/(ratio·k_f)
    ratio = (
        linear.particle.magnetic_coefficient
        / linear.model_particle.magnetic_coefficient
        * mismatch.force_scale
    )
    c = linear.particle.drag_coefficient
    k_f = c / (ratio * tau)
    # the same current limit: the output limit scales with the current squared
    f_max = linear.output_limit * (u_max / linear.i_max) ** 2
    ise_lin = ise_of(PID(kp=k_f, tf=tf, u_min=-f_max, u_max=f_max), linear)

    durations = np.array([tr.duration for tr in trajs])
    predicted = {
        "square": np.full(n_s, float(ise_sq[j].sum(axis=-1).mean())),
        "linear": np.array([float(np.sum(lag_ise(tr.t, tr.pos, tau))) for tr in trajs]),
    }
    scale = fixed_duration / durations
    exponents = {}
    for name, arr in (("square", ise_sq), ("linear", ise_lin)):
        tot = arr.sum(axis=-1)
        exponents[(name, "total")] = speed_exponents(speeds, tot, predicted[name], confidence)
        exponents[(name, "fixed")] = speed_exponents(
            speeds, tot * scale[:, None], predicted[name] * scale, confidence
        )
    # the planned path's length, which times the reference (T = L/v); the sampled
    # reference's polyline cuts its corners and is about 1 % shorter
    length = float(arc_length(path)[-1])
    return Counterfactual(
        speeds=speeds,
        durations=durations,
        path_length=length,
        tau_linear=float(tau),
        force_gain=float(k_f),
        ise={"square": ise_sq, "linear": ise_lin},
        predicted=predicted,
        exponents=exponents,
        error_over_length=float(np.sqrt(ise_sq[j].sum(axis=-1).mean() / durations[j]) / length),
    )
