"""Fig 13's mechanism: how the ISE of a proportional loop scales with the reference speed
when the coils pull with a force ∝ current², against a loop whose force is ∝ its output,
in the model, on the path of the rig runs.

The loop equations (per axis, overdamped: the particle's ``m/c`` of microseconds is far
below the loop's second-long time scale, so ``c·ṗ = F``):

* **square-law actuation** (the coils pull, ``F ∝ I²``; the P loop's output is the current,
  ``I = k_p·e``, the allocation's ``"paper"`` mode): with both axes driven the force is a
  quadratic form of the two currents, ``F = k_p²·Q_p(e)`` with ``Q`` homogeneous of degree
  2. Tracking at the reference's speed ``v`` along the direction ``d`` (quasi-static: the
  error follows the speed) needs ``k_p²·Q(e) = c·v·d``, so ``e = √(c·v)/k_p · g(d, p)``
  with ``Q(g) = d``: the error grows as ``√v``. The run's ISE is then
  ``∫|e|² dt = (c/k_p²) ∫|g|² v dt = (c/k_p²) ∫₀ᴸ |g|² ds``, an integral along the path:
  **the total ISE does not depend on the speed** (exponent 0). Neglected: the error's own
  dynamics at the start, the bends and the stop, terms of the order of the error over the
  path length (``e/L``, :attr:`Result.error_over_length`).
* **linear actuation** (the allocation's ``"force"`` mode takes the square root,
  ``I = √(F/f)``, so the force is the output, ``F = k_f·e``): ``c·ṗ = k_f·(r − p)``, a
  first-order lag of ``τ = c/k_f``. Steadily ``e = τ·v``, so
  ``ISE = τ² ∫ v² dt = τ²·κ·v̄·L`` (``κ = mean(v²)/v̄²``, the same at every speed since the
  speed profile keeps its shape, the time scaled by ``1/v̄``): ``∝ v̄¹``, less the error
  missing while the lag builds up and decays at the ends, a relative ``O(v̄τ/L)`` — on the
  paper's path (``L`` ≈ 3.1 mm, ``τ`` ≈ 2 s, 25–100 µm/s) an exponent near 0.95. The
  prediction is computed exactly for the lag on the path
  (:func:`magcarrier.analysis.lag.lag_ise` at every speed), not from the expansion.
* **fixed-duration ISE**: the same mean squared error accumulated over a duration ``T0``
  the same at every speed, ``ISE·T0/T`` with the run's ``T = L/v̄``: its exponent is the
  total's plus one (square law 1, linear about 1.95).

Both loops run the P gain of the paper-like gain file (``data/gains/rig_paperlike.json``;
the linear loop's ``k_f`` is chosen so that the two loops' total ISEs are equal at
``Params.match_speed``) on the simulated rig's plant (the four-coil model at the physical
core factor, with the simulated rig's model mismatch: the true force 26 % below the
controller's model), along the planned path of the rig runs, with camera noise and
Brownian motion, every seed at every speed in one batch per loop. The
exponent of each seed's ISE against the speed is a log-log least-squares fit
(:func:`magcarrier.analysis.lag.speed_exponent`); the interval is a BCa bootstrap of their
mean over the seeds (:func:`magcarrier.analysis.statistics.paired_difference` against 0),
so it measures what the noise does to the exponent, not a plant's uncertainty.

:func:`paper_trend` reads the paper's three Fig 13 ISEs (:data:`magcarrier.paper.FIG13_PAPER_ISE`):
their exponent with its regression interval, the pairwise exponents, whether each axis
rises with the speed, and their scatter about their trend. The runs and fits are
:mod:`magcarrier.analysis.speed_scaling`'s; the study reads the gain file and the path and
keeps the paper's numbers. Presented by
:mod:`magcarrier.reporting.sections.rig_tracking` with the rig runs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import NDArray

from magcarrier import paper
from magcarrier.analysis.speed_scaling import (
    ACTUATIONS,
    MEASURES,
    Counterfactual,
    Exponent,
    PaperTrend,
    counterfactual_runs,
    power_law_trend,
)
from magcarrier.analysis.statistics import CONFIDENCE, check_confidence
from magcarrier.control.disturbances import Mismatch
from magcarrier.control.gains import GAINS_DIR
from magcarrier.control.metrics import M2_TO_MM2
from magcarrier.experiments.params import check_fields
from magcarrier.validation import require

__all__ = [
    "ACTUATIONS",
    "MEASURES",
    "Exponent",
    "PaperTrend",
    "Params",
    "Result",
    "paper_trend",
    "run",
    "tables",
]


@dataclass(frozen=True)
class Params:
    """Inputs of the counterfactual runs.

    Parameters
    ----------
    speeds : tuple of float
        Average reference speeds, m/s (>= 3 distinct, > 0).
    seeds : int
        Noise seeds per speed and loop (>= 3).
    match_speed : float
        One of ``speeds``: where the linear loop's gain makes its total ISE equal the
        square-law loop's, m/s.
    fixed_duration : float
        ``T0`` of the fixed-duration ISE, s (> 0).
    noise_std : float
        Camera position noise per axis, m (>= 0).
    brownian : bool
        Brownian motion of the particle.
    scene : str
        Shipped scene whose planned path the runs follow (the rig runs': ``"paper"``).
    gains : str
        Rig gain file of the P loop, under ``data/gains``.
    mismatch : Mismatch
        The true plant against the controller's model (default the simulated rig's: core
        factor and susceptibility each 10 % low).
    confidence : float
        Level of the exponents' intervals, in (0, 1).
    """

    speeds: tuple[float, ...] = (25e-6, 35e-6, 44e-6, 58e-6, 75e-6, 100e-6)
    seeds: int = 8
    match_speed: float = 44e-6
    fixed_duration: float = 60.0
    noise_std: float = 2e-6
    brownian: bool = True
    scene: str = "paper"
    gains: str = "rig_paperlike.json"
    mismatch: Mismatch = field(
        default_factory=lambda: Mismatch(core_factor=-0.1, susceptibility=-0.1)
    )
    confidence: float = CONFIDENCE

    def __post_init__(self) -> None:
        check_fields(
            self,
            positive=("match_speed", "fixed_duration"),
            nonnegative=("noise_std",),
            counts={"seeds": 3},
        )
        v = np.asarray(self.speeds, dtype=float)
        require(
            v.ndim == 1 and np.all(np.isfinite(v) & (v > 0)) and len(np.unique(v)) >= 3,
            "speeds",
            self.speeds,
            "at least 3 distinct speeds > 0 (m/s)",
        )
        require(
            bool(np.any(np.isclose(v, self.match_speed, rtol=1e-9, atol=0))),
            "match_speed",
            self.match_speed,
            f"one of speeds {self.speeds}",
        )
        check_confidence(self.confidence)


def paper_trend(
    values: Mapping[float, tuple[float, float]] | None = None, confidence: float = CONFIDENCE
) -> PaperTrend:
    """The paper's Fig 13 trend: :func:`~magcarrier.analysis.speed_scaling.power_law_trend`
    of ``values`` (speed, m/s → ISE x, y, mm²·s), by default the paper's
    (:data:`magcarrier.paper.FIG13_PAPER_ISE`), at the interval level ``confidence``."""
    return power_law_trend(paper.FIG13_PAPER_ISE if values is None else values, confidence)


@dataclass(frozen=True, eq=False)
class Result(Counterfactual):
    """The counterfactual runs (the attributes of
    :class:`~magcarrier.analysis.speed_scaling.Counterfactual`) and the paper's trend (SI).

    The square law's predicted ISE is the constant through its simulated mean at
    ``match_speed``; the linear loop's is the lag's on the path.

    Attributes
    ----------
    params : Params
    kp : float
        The square-law loop's P gain, A/m; ``u_max`` its current limit, A.
    gain_source : str or None
        The gain file's recorded provenance.
    paper : PaperTrend
    """

    params: Params
    kp: float
    u_max: float
    gain_source: str | None
    paper: PaperTrend = field(default_factory=paper_trend)

    def fixed(self, actuation: str) -> NDArray[np.float64]:
        """Fixed-duration ISE x + y of one loop, m²·s, shape (S, K): ``ISE·T0/T``."""
        return self.ise[actuation].sum(axis=-1) * (
            self.params.fixed_duration / self.durations[:, None]
        )


def run(params: Params | None = None) -> Result:
    """Run both loops at every speed and seed (one batch per loop) and fit the exponents.

    Returns
    -------
    Result

    Raises
    ------
    GainFileError
        When the gain file cannot be read.
    ParameterError
        When its loop is not proportional-only.
    """
    from magcarrier.experiments._common import planned
    from magcarrier.rig.run.run_info import gain_provenance
    from magcarrier.rig.run.session import RIG_GAINS, read_rig_gains

    p = params or Params()
    # the file's parameters over the rig's PID defaults, as `magcarrier rig run --gains` reads it
    gains = {**RIG_GAINS["pid"], **read_rig_gains(GAINS_DIR / p.gains, "pid")}
    kp, tf, u_max = float(gains["kp"]), float(gains["tf"]), float(gains["u_max"])
    require(
        float(gains["ki"]) == 0.0 and float(gains["kd"]) == 0.0,
        "gains",
        p.gains,
        "a proportional-only rig gain file (ki = kd = 0): the loop equations are a P loop's",
    )
    _, path = planned(p.scene)
    cf = counterfactual_runs(
        path,
        p.speeds,
        seeds=p.seeds,
        kp=kp,
        tf=tf,
        u_max=u_max,
        mismatch=p.mismatch,
        noise_std=p.noise_std,
        brownian=p.brownian,
        match_speed=p.match_speed,
        fixed_duration=p.fixed_duration,
        confidence=p.confidence,
    )
    return Result(
        params=p,
        kp=kp,
        u_max=u_max,
        gain_source=gain_provenance(GAINS_DIR / p.gains),
        paper=paper_trend(confidence=p.confidence),
        **{f.name: getattr(cf, f.name) for f in fields(cf)},
    )


def tables(res: Result) -> dict[str, dict[str, NDArray]]:
    """CSV columns: per speed, each loop's ISE (mean and range over the seeds) and prediction.

    Returns
    -------
    dict
        ``fig13_mechanism``.
    """
    cols: dict[str, NDArray] = {
        "speed_um_s": res.speeds * 1e6,
        "duration_s": res.durations,
    }
    for name in ACTUATIONS:
        tot = res.ise[name].sum(axis=-1) * M2_TO_MM2
        fix = res.fixed(name) * M2_TO_MM2
        cols[f"{name}_total_mm2s"] = tot.mean(axis=1)
        cols[f"{name}_total_min_mm2s"] = tot.min(axis=1)
        cols[f"{name}_total_max_mm2s"] = tot.max(axis=1)
        cols[f"{name}_fixed_mm2s"] = fix.mean(axis=1)
        cols[f"{name}_predicted_total_mm2s"] = res.predicted[name] * M2_TO_MM2
    return {"fig13_mechanism": cols}
