"""The statistics the studies share: intervals of a failure fraction and of a median, and
paired differences over plant draws with a bootstrap interval.

A claim "A beats B" in this package rests on :func:`paired_difference`: A and B run on the
*same* draws (plants, seeds), the per-draw differences are resampled (scipy's BCa
bootstrap), and the claim needs the interval to exclude 0. An interval of zero width
(every draw gives the same difference, e.g. a deterministic comparison run once per draw
with identical draws) is *not* evidence: :attr:`PairedDifference.degenerate` marks it, and
:attr:`PairedDifference.resolved` is then False. :func:`failed_runs` is the failure rule
the comparisons count: not reached, stopped (left the reservoir, collided, non-finite), or
an error metric more than :data:`FAILURE_FACTOR` times the reference controller's on the
same draw.

A calibrated host against an uncalibrated one is judged per seed by relative change:
:func:`rel_change` per pair, :func:`paired_change` its mean with a Student-t interval,
:func:`change_verdict` what that interval says, and :func:`share_of_oracle` how much of
an oracle's change (the host given the true plant) the calibration makes.

Examples
--------
>>> import numpy as np
>>> d = paired_difference(np.array([1.0, 1.2, 0.9, 1.1, 1.3]), np.array([2.0, 2.1, 1.8, 2.3, 2.2]))
>>> d.resolved, d.mean < 0
(True, True)
>>> paired_difference(np.ones(5), np.zeros(5)).degenerate
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import require

__all__ = [
    "CONFIDENCE",
    "FAILURE_FACTOR",
    "SHARE_RESAMPLES",
    "UNRESOLVED",
    "PairedDifference",
    "change_verdict",
    "check_confidence",
    "failed_runs",
    "failure_interval",
    "median_interval",
    "paired_change",
    "paired_difference",
    "rel_change",
    "share_of_oracle",
    "zero_spread",
]

CONFIDENCE = 0.95
"""Default level of every interval (95 %)."""

FAILURE_FACTOR = 10.0
"""A run whose ISE or SSE exceeds this many times the reference controller's on the same
draw counts as failed (it did not diverge numerically, but it did not control either)."""


def check_confidence(confidence: float) -> float:
    """``confidence`` validated to lie in (0, 1).

    Parameters
    ----------
    confidence : float

    Returns
    -------
    float

    Raises
    ------
    ParameterError
        Outside (0, 1).
    """
    require(0.0 < confidence < 1.0, "confidence", confidence, "in (0, 1)")
    return float(confidence)


def failure_interval(
    k: ArrayLike, n: ArrayLike, confidence: float = CONFIDENCE
) -> tuple[NDArray, NDArray]:
    """Wilson score interval of a failure fraction ``k / n`` at level ``confidence``.

    :func:`magcarrier.sweep.summary.wilson` with ``z`` the standard normal quantile
    of ``(1 + confidence) / 2``, with the bounds set exactly to 0 at ``k = 0`` and 1 at
    ``k = n`` (the closed form leaves ±1e-17 there).

    Parameters
    ----------
    k, n : array_like of int
        Failed runs and runs (n >= 1), same shape.
    confidence : float
        In (0, 1).

    Returns
    -------
    lo, hi : ndarray
        The bounds, in [0, 1].
    """
    from scipy.stats import norm

    from magcarrier.sweep.summary import wilson

    z = float(norm.ppf(0.5 + check_confidence(confidence) / 2))
    k = np.asarray(k)
    n = np.asarray(n)
    lo, hi = wilson(k, n, z=z)
    return np.where(k == 0, 0.0, np.clip(lo, 0, 1)), np.where(k == n, 1.0, np.clip(hi, 0, 1))


def median_interval(x: ArrayLike, confidence: float = CONFIDENCE) -> tuple[NDArray, ...]:
    """Median over the last axis and its distribution-free confidence interval.

    The interval is ``[x_(l), x_(n+1-l)]`` (order statistics, 1-based) with ``l`` the
    largest integer whose ``P(K <= l - 1) <= (1 - confidence) / 2`` for
    ``K ~ Binomial(n, 1/2)``, as :func:`scipy.stats.quantile_test` gives for ``p = 0.5``;
    NaN when no ``l >= 1`` qualifies (fewer than 6 samples at 95 %). Non-finite samples
    count as ``+inf`` (a diverged run is the worst).

    Parameters
    ----------
    x : array_like, shape (..., n)
        Samples.
    confidence : float
        In (0, 1).

    Returns
    -------
    median, lo, hi : ndarray, shape (...)
    """
    from scipy.stats import binom

    confidence = check_confidence(confidence)
    x = np.asarray(x, dtype=float)
    x = np.sort(np.where(np.isfinite(x), x, np.inf), axis=-1)
    n = x.shape[-1]
    with np.errstate(invalid="ignore"):
        med = np.median(x, axis=-1)
    ls = np.arange(1, n // 2 + 1)
    ok = ls[binom.cdf(ls - 1, n, 0.5) <= (1.0 - confidence) / 2]
    if ok.size == 0:
        nan = np.full(med.shape, np.nan)
        return med, nan, nan.copy()
    lo_i = int(ok.max())
    return med, x[..., lo_i - 1], x[..., n - lo_i]


@dataclass(frozen=True)
class PairedDifference:
    """Mean of the per-draw differences ``a − b`` and its bootstrap interval.

    Parameters
    ----------
    mean : float
        Mean difference, in the metric's unit (or a fraction for a relative difference).
    lo, hi : float
        The interval (NaN with fewer than 2 pairs).
    n : int
        Pairs used (both finite).
    confidence : float
        The interval's level.
    degenerate : bool
        Every pair gives the same difference: the interval has zero width and says
        nothing about the spread over draws.
    """

    mean: float
    lo: float
    hi: float
    n: int
    confidence: float
    degenerate: bool

    @property
    def resolved(self) -> bool:
        """The interval excludes 0 and is not degenerate (a claim "a ≠ b" may be made)."""
        return (
            not self.degenerate
            and np.isfinite(self.lo)
            and np.isfinite(self.hi)
            and (self.lo > 0 or self.hi < 0)
        )

    @property
    def sign(self) -> int:
        """+1 (a > b resolved), −1 (a < b resolved) or 0 (not resolved)."""
        if not self.resolved:
            return 0
        return 1 if self.lo > 0 else -1


def zero_spread(values: ArrayLike) -> bool:
    """Whether every finite value is the same, to round-off (1e-12 of the mean's size).

    An interval over such per-draw statistics has zero width: it measures nothing about the
    spread over the draws, so no difference is claimed from it.

    Parameters
    ----------
    values : array_like, shape (n,)
        Per-draw statistics (non-finite ones are ignored).

    Returns
    -------
    bool
        False for fewer than two finite values (no interval at all, not a degenerate one).

    Examples
    --------
    >>> zero_spread([0.3, 0.3, 0.3]), zero_spread([0.3, 0.31]), zero_spread([0.3])
    (True, False, False)
    """
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if v.size < 2:
        return False
    return bool(np.ptp(v) <= 1e-12 * max(1.0, abs(float(v.mean()))))


def paired_difference(
    a: ArrayLike,
    b: ArrayLike,
    *,
    relative: bool = False,
    confidence: float = CONFIDENCE,
    n_resamples: int = 9999,
    seed: int = 0,
) -> PairedDifference:
    """Mean of ``a − b`` over paired draws, with a BCa bootstrap interval.

    Parameters
    ----------
    a, b : array_like, shape (n,)
        One value per draw (plant, seed) for each arm, paired by index. Pairs where either
        is non-finite are dropped.
    relative : bool
        Compare ``(a − b) / b`` per draw (a fraction) instead of ``a − b``.
    confidence : float
        In (0, 1).
    n_resamples : int
        Bootstrap resamples (fixed ``seed``: the same interval on every run).
    seed : int
        Seed of the resampling.

    Returns
    -------
    PairedDifference

    Raises
    ------
    ParameterError
        On arrays of different shapes or a confidence outside (0, 1).
    """
    from scipy import stats

    confidence = check_confidence(confidence)
    a = np.asarray(a, dtype=float).ravel()
    b = np.asarray(b, dtype=float).ravel()
    require(a.shape == b.shape, "b", b.shape, f"the shape of a, {a.shape}")
    d = (a - b) / b if relative else a - b
    d = d[np.isfinite(d)]
    n = int(d.size)
    if n == 0:
        return PairedDifference(np.nan, np.nan, np.nan, 0, confidence, False)
    mean = float(d.mean())
    if n < 2:
        return PairedDifference(mean, np.nan, np.nan, n, confidence, False)
    if zero_spread(d):
        # every draw gives the same difference (to round-off): the bootstrap would return
        # [m, m], an interval that measures nothing about the spread over draws
        return PairedDifference(mean, mean, mean, n, confidence, True)

    def interval(method: str) -> tuple[float, float]:
        res = stats.bootstrap(
            (d,),
            np.mean,
            confidence_level=confidence,
            n_resamples=n_resamples,
            method=method,
            rng=np.random.default_rng(seed),
        )
        return float(res.confidence_interval.low), float(res.confidence_interval.high)

    lo, hi = interval("BCa")
    if not (np.isfinite(lo) and np.isfinite(hi)):  # BCa can fail on tiny samples
        lo, hi = interval("percentile")
    return PairedDifference(mean, lo, hi, n, confidence, False)


def failed_runs(
    ok: ArrayLike,
    metrics: ArrayLike,
    reference: ArrayLike,
    factor: float = FAILURE_FACTOR,
) -> NDArray[np.bool_]:
    """Which runs failed: not ok, a non-finite metric, or a metric over ``factor`` × the
    reference controller's on the same draw.

    Parameters
    ----------
    ok : array_like of bool, shape (n,)
        Reached the goal and was not stopped (left the reservoir, collided, runaway).
    metrics : array_like, shape (n, m)
        The run's error metrics (e.g. ISE and SSE), one column each.
    reference : array_like, shape (n, m)
        The same metrics of the reference controller (the PID) on the same draws.
    factor : float
        Failure threshold (> 1).

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    require(factor > 1, "factor", factor, "> 1")
    ok = np.asarray(ok, dtype=bool)
    m = np.atleast_2d(np.asarray(metrics, dtype=float).T).T
    r = np.atleast_2d(np.asarray(reference, dtype=float).T).T
    with np.errstate(invalid="ignore"):
        worse = np.any(~np.isfinite(m) | (m > factor * r), axis=-1)
    return ~ok | worse


def rel_change(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-pair relative change (b − a)/a, %: the statistic of :func:`paired_change`.

    Per seed, not of the arms' means: the arms run each seed with the same noise (Brownian
    motion, drift, camera), so what varies from seed to seed largely cancels in the pair.

    Parameters
    ----------
    a, b : ndarray, shape (n,)
        The two arms' values, paired by index.

    Returns
    -------
    ndarray, shape (n,)
        %.
    """
    return (b - a) / a * 100


def paired_change(a: NDArray[np.float64], b: NDArray[np.float64]) -> tuple[float, float, float]:
    """Mean relative change (b − a)/a in % with its 95 % Student-t interval over the pairs.

    Parameters
    ----------
    a, b : ndarray, shape (n,)
        As for :func:`rel_change`.

    Returns
    -------
    tuple of 3 floats
        ``(mean, lo, hi)``, % (:func:`magcarrier.sweep.summary.mean_ci`; NaN interval
        for fewer than 2 pairs).
    """
    from magcarrier.sweep.summary import mean_ci

    return mean_ci(rel_change(a, b))


UNRESOLVED = "unresolved"
""":func:`change_verdict` of a paired change whose 95 % interval holds 0."""


def change_verdict(lo: float, hi: float) -> str:
    """What the 95 % interval [lo, hi] of a paired change says.

    Parameters
    ----------
    lo, hi : float
        The interval.

    Returns
    -------
    str
        ``"lowers"`` / ``"raises"`` when it excludes 0, else :data:`UNRESOLVED` (also for
        a NaN interval: fewer than two seeds resolve nothing).
    """
    if hi < 0:
        return "lowers"
    if lo > 0:
        return "raises"
    return UNRESOLVED


SHARE_RESAMPLES = 9999
"""Bootstrap resamples of :func:`share_of_oracle`'s interval."""


def share_of_oracle(d: dict[str, NDArray[np.float64]]) -> tuple[float, float, float]:
    """The part of the oracle's change the calibration makes, with a 95 % interval.

    ``(mean(uncalibrated) − mean(calibrated)) / (mean(uncalibrated) − mean(oracle))``:
    1 when the calibration does as well as knowing the plant, 0 when it does nothing.
    The interval is scipy's paired BCa bootstrap over the seeds (resampled together,
    :data:`SHARE_RESAMPLES` resamples, a fixed seed: the same data give the same interval).

    Parameters
    ----------
    d : dict
        ``{"uncalibrated", "calibrated", "oracle"}``: per-seed values, (n_seeds,) each,
        n_seeds >= 2, the same seed at the same index.

    Returns
    -------
    tuple of 3 floats
        ``(share, lo, hi)``, fractions (NaN interval if the bootstrap cannot form one).

    Raises
    ------
    ValueError
        If an arm is missing, the arms' counts differ or are < 2, a value is not finite, or
        the uncalibrated and oracle means are equal (no change to take a share of).
    """
    import warnings

    from scipy import stats

    missing = [a for a in ("uncalibrated", "calibrated", "oracle") if a not in d]
    require(not missing, "d", sorted(d), "the arms uncalibrated, calibrated and oracle")
    arms = (
        np.asarray(d["uncalibrated"], dtype=float),
        np.asarray(d["calibrated"], dtype=float),
        np.asarray(d["oracle"], dtype=float),
    )
    n = arms[0].size
    require(n >= 2 and all(a.size == n for a in arms), "d (seeds per arm)",
            [a.size for a in arms], "the three arms' equal counts, >= 2")  # fmt: skip
    for name, a in zip(("uncalibrated", "calibrated", "oracle"), arms, strict=True):
        require(bool(np.isfinite(a).all()), f"d[{name!r}]", a.tolist(), "finite values")
    require(arms[0].mean() != arms[2].mean(), "d (means)", float(arms[0].mean()),
            "an oracle mean different from the uncalibrated mean")  # fmt: skip

    def share(u: NDArray[np.float64], c: NDArray[np.float64], o: NDArray[np.float64],
              axis: int = -1) -> NDArray[np.float64]:  # fmt: skip
        mu = u.mean(axis=axis)
        return (mu - c.mean(axis=axis)) / (mu - o.mean(axis=axis))

    # a ratio of the arms' means, not a mean of per-seed ratios: on a seed where the
    # oracle happens to change little, a per-seed ratio divides by almost nothing
    point = float(share(*arms))
    with np.errstate(divide="ignore", invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)  # NaN: said so
        ci = stats.bootstrap(
            arms, share, paired=True, vectorized=True, n_resamples=SHARE_RESAMPLES,
            method="BCa", rng=np.random.default_rng(0),
        ).confidence_interval  # fmt: skip
    return point, float(ci.low), float(ci.high)
