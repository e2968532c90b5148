"""Fig 4 and Eq 9: the cubic fit of ∂B̃²/∂x, the units of Eq 9 and the constant b.

:func:`run` fits Eq 8's ``|∂B̃²/∂x|`` with :func:`magcarrier.physics.eq9_fit.fit_eq9`,
evaluates Eq 8, Eq 9 and ``b`` where the paper does, and fits the paper's Eq 9 as a scale
and a shift of our cubic (:func:`scale_and_shift`): what one multiplying input of Eq 8
would explain the difference; :func:`tables` gives the CSV columns of the ``02_curve_fit``
notebook. Its report rows (our coefficients beside
:data:`magcarrier.paper.EQ9_COEFFS_PAPER`), notes and Fig 4 are
:mod:`magcarrier.reporting.sections.curve_fit`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier import paper
from magcarrier.physics.coil import Coil
from magcarrier.physics.eq9_fit import CubicFit, FitRange, axial_db2_dx, fit_eq9
from magcarrier.validation import require, require_finite_array

__all__ = [
    "B_MEAN_RANGE",
    "RATIO_FLOOR",
    "Params",
    "Result",
    "ScaleShift",
    "run",
    "scale_and_shift",
    "tables",
]

#: The Eq 9 / fit ratio is compared where our fit exceeds this share of its maximum.
RATIO_FLOOR = 0.02

#: Range of x over which the paper's b is compared with the mean of Eq 9 (m).
B_MEAN_RANGE = (10e-3, 20e-3)


@dataclass(frozen=True)
class Params:
    """Inputs of the Eq 9 fit.

    Parameters
    ----------
    coil : Coil
        The coil (default: the paper's, μr = 100).
    fit_range : FitRange
        Where Eq 8 is sampled and fitted (default 0–30 mm, 301 samples).
    b_mean_range : tuple of 2 float
        Interval of x over which the mean of Eq 9 is compared with ``b``, m
        (``0 <= lo < hi``).

    Raises
    ------
    ParameterError
        When ``b_mean_range`` is not an increasing pair of non-negative distances.
    """

    coil: Coil = field(default_factory=Coil)
    fit_range: FitRange = field(default_factory=FitRange)
    b_mean_range: tuple[float, float] = B_MEAN_RANGE

    def __post_init__(self) -> None:
        lo, hi = self.b_mean_range
        require(0 <= lo < hi, "b_mean_range", self.b_mean_range, "0 <= lo < hi (m)")


@dataclass(frozen=True)
class ScaleShift:
    """The least-squares ``target ≈ scale·base + shift`` of two curves on the same samples.

    Parameters
    ----------
    scale : float
        The factor on ``base`` (dimensionless).
    shift : float
        The offset, in the curves' unit.
    rms_rel : float
        RMS of ``target − (scale·base + shift)`` over the RMS of ``target``
        (dimensionless): what one scale and one offset leave unexplained.
    """

    scale: float
    shift: float
    rms_rel: float


def scale_and_shift(target: ArrayLike, base: ArrayLike) -> ScaleShift:
    """Fit ``target ≈ scale·base + shift`` by least squares.

    Parameters
    ----------
    target, base : array_like, shape (n,)
        The two curves on the same n >= 2 samples, in one unit; ``base`` not constant
        and ``target`` not all zero.

    Returns
    -------
    ScaleShift

    Raises
    ------
    ParameterError
        On non-finite values, shapes that differ, a constant ``base`` (no scale can be
        told from a shift) or an all-zero ``target``.

    Examples
    --------
    >>> f = scale_and_shift([3.0, 5.0, 7.0], [1.0, 2.0, 3.0])
    >>> round(f.scale, 12), round(f.shift, 12), round(f.rms_rel, 12)
    (2.0, 1.0, 0.0)
    """
    y = require_finite_array("target", target)
    x = require_finite_array("base", base)
    require(x.shape == y.shape and x.ndim == 1, "base", x.shape, f"the shape of target {y.shape}")
    require(np.ptp(x) > 0, "base", x, "not constant (a scale needs a varying base)")
    require(np.any(y != 0), "target", y, "not all zero")
    design = np.column_stack([x, np.ones_like(x)])
    (k, c), *_ = np.linalg.lstsq(design, y, rcond=None)
    resid = y - (k * x + c)
    return ScaleShift(float(k), float(c), float(np.sqrt(np.mean(resid**2) / np.mean(y**2))))


@dataclass(frozen=True)
class Result:
    """The fit and the values of Eq 8, Eq 9 and b that the section compares.

    Parameters
    ----------
    params : Params
    fit : CubicFit
        Our cubic (SI: x in m, values in T²/m).
    eq8_at_b : float
        Eq 8's ``|∂B̃²/∂x|`` at :data:`magcarrier.paper.B_DISTANCE`, 1 A, T²/m.
    eq9_at_b : float
        The paper's Eq 9 at the same distance, T²/m (Eq 9 read in mT²/mm).
    fit_at_b : float
        Our cubic at the same distance, T²/m.
    eq9_root : float
        The smallest positive root of the paper's Eq 9, m (NaN if none in 0–100 mm).
    eq9_mean : float
        Mean of the paper's Eq 9 over ``params.b_mean_range``, T²/m.
    ratio_paper_ours : ndarray, shape (m,)
        The paper's Eq 9 over our cubic at the fit samples where the fit exceeds
        :data:`RATIO_FLOOR` of its maximum (dimensionless).
    ratio_range : tuple of 2 float
        The x range of those samples, m.
    eq9_scale : ScaleShift
        The paper's Eq 9 as a scale and a shift (T²/m) of our cubic over the fit samples.
    fit_rms_rel : float
        Our cubic's own misfit of Eq 8: RMS residual over the RMS of the samples.
    db2_core_exponent : float
        How ``|∂B̃²/∂x|`` scales with the core factor on the model (``∝ μr^p``; 2, as
        Eq 8 is linear in μr).
    core_factor_equivalent : float
        The core factor at which Eq 8 gives ``eq9_scale.scale`` × ours:
        ``μr·scale^(1/p)``.
    """

    params: Params
    fit: CubicFit
    eq8_at_b: float
    eq9_at_b: float
    fit_at_b: float
    eq9_root: float
    eq9_mean: float
    ratio_paper_ours: NDArray[np.float64]
    ratio_range: tuple[float, float]
    eq9_scale: ScaleShift
    fit_rms_rel: float
    db2_core_exponent: float
    core_factor_equivalent: float

    @property
    def field_factor(self) -> float:
        """The factor on the field that gives the paper's Eq 9: ``B ∝ μr`` in Eq 8, so the
        equivalent core factor over ours (dimensionless)."""
        return self.core_factor_equivalent / self.params.coil.core_factor


def run(params: Params | None = None) -> Result:
    """Fit Eq 8 with a cubic and evaluate Eq 8, Eq 9 and b where the paper does.

    Parameters
    ----------
    params : Params, optional
        Default ``Params()``.

    Returns
    -------
    Result

    Examples
    --------
    >>> res = run(Params(fit_range=FitRange(0.0, 30e-3, 31)))
    >>> round(res.fit.r2, 3)
    0.999
    """
    p = Params() if params is None else params
    fit = fit_eq9(p.coil, p.fit_range)
    xb = np.array([paper.B_DISTANCE])
    # Eq 9's coefficients are printed for x in mm, so its roots come out in mm; the first
    # positive one (below 100 mm, past any sensible fit range) marks where the paper's fit
    # range must have ended, since the magnitude it fits never changes sign
    roots = np.roots(paper.EQ9_COEFFS_PAPER)
    real = np.sort(roots[np.isreal(roots)].real)
    pos = real[(real > 0) & (real < 100)]
    # far from the coil both curves approach zero and their ratio is noise: compare them
    # only where our fit is still a sizeable share of its peak
    strong = fit(fit.x) > RATIO_FLOOR * np.max(fit(fit.x))
    # both curves are cubics fitted to Eq 8 over nearly the same range, so a multiplying
    # input of Eq 8 (core factor, current) would make the paper's exactly a scale of ours
    # (least squares is linear); the shift takes up a different end of the fit range
    scaled = scale_and_shift(paper.eq9_paper(fit.x), fit(fit.x))
    # the power of μr in ∂B̃²/∂x, measured on the model (doubling μr) rather than assumed
    k = 2.0
    doubled = dataclasses.replace(p.coil, core_factor=k * p.coil.core_factor)
    expo = math.log(float(axial_db2_dx(doubled, xb)[0] / axial_db2_dx(p.coil, xb)[0])) / math.log(k)
    return Result(
        params=p,
        fit=fit,
        eq8_at_b=float(axial_db2_dx(p.coil, xb)[0]),
        eq9_at_b=float(paper.eq9_paper(paper.B_DISTANCE)),
        fit_at_b=float(fit(xb)[0]),
        eq9_root=float(pos[0] * 1e-3) if pos.size else float("nan"),
        eq9_mean=paper.eq9_mean(*p.b_mean_range),
        ratio_paper_ours=paper.eq9_paper(fit.x[strong]) / fit(fit.x[strong]),
        ratio_range=(float(fit.x[strong][0]), float(fit.x[strong][-1])),
        eq9_scale=scaled,
        fit_rms_rel=float(np.sqrt(np.mean(fit.residuals**2) / np.mean(fit.y**2))),
        db2_core_exponent=expo,
        core_factor_equivalent=p.coil.core_factor * scaled.scale ** (1.0 / expo),
    )


def tables(res: Result) -> dict[str, dict[str, NDArray]]:
    """CSV columns behind Fig 4: the samples with fit and residual, and the coefficients.

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict
        ``{"fig04_samples": ..., "eq9_coefficients": ...}`` (x in mm, T²/m; the
        coefficients in the paper's mT²/mm per mm^k and in SI).
    """
    fit = res.fit
    return {
        "fig04_samples": {
            "x_mm": fit.x * 1e3,
            "dB2_dx_T2_per_m": fit.y,
            "fit_T2_per_m": fit(fit.x),
            "residual_T2_per_m": fit.residuals,
        },
        "eq9_coefficients": {
            "power": np.arange(3, -1, -1),
            "paper_mT2_per_mm": np.array(paper.EQ9_COEFFS_PAPER),
            "ours_mT2_per_mm": fit.coeffs_paper_units,
            "ours_SI": fit.coeffs_si,
        },
    }
