"""Eq 9: the cubic fit of ``|∂B̃²/∂x|`` along the coil axis (scipy least squares).

The paper fits a cubic to ``∂B̃²/∂x`` computed from Eq 8 (``B̃`` = field per ampere)
and prints ``−17.15x³ + 1264x² − 31360x + 267100``; see :mod:`magcarrier.paper` for
its units (mT²/mm, x in mm) and sign (the magnitude: the derivative toward the coil).
Here the samples are Eq 8's analytic derivative ``2 B̃ dB̃/dz`` (from the exact
axial Jacobian of :meth:`magcarrier.physics.coil.Coil.field_cyl`), the fit is linear least
squares (:func:`scipy.linalg.lstsq`) in the scaled variable ``x/x_max`` for
conditioning, and the coefficients are returned both in SI and in the paper's units.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lstsq

from magcarrier.paper import EQ9_UNIT_SI
from magcarrier.physics.coil import Coil
from magcarrier.validation import require, require_finite_array, require_int, require_positive

__all__ = ["CubicFit", "FitRange", "axial_db2_dx", "fit_cubic", "fit_eq9"]


@dataclass(frozen=True)
class FitRange:
    """Sampling of the axis for the fit.

    Parameters
    ----------
    start : float
        Closest distance to the face (m), >= 0; default 0.
    stop : float
        Farthest distance (m), > ``start``; default 30 mm (the paper's polynomial
        turns negative just beyond, so its fit cannot have gone much further).
    samples : int
        Number of equally spaced samples, >= 5.
    """

    start: float = 0.0
    stop: float = 30e-3
    samples: int = 301

    def __post_init__(self) -> None:
        require_positive("start", self.start, allow_zero=True)
        require_positive("stop", self.stop)
        require(self.stop > self.start, "stop", self.stop, f"> start ({self.start:g})")
        require_int("samples", self.samples, minimum=5)

    @property
    def x(self) -> NDArray[np.float64]:
        """Sample positions (m), shape (samples,)."""
        return np.linspace(self.start, self.stop, self.samples)


@dataclass(frozen=True)
class CubicFit:
    """Result of :func:`fit_eq9`.

    Attributes
    ----------
    x : ndarray, shape (n,)
        Sample distances from the face (m).
    y : ndarray, shape (n,)
        ``|∂B̃²/∂x|`` samples (T²/(m·A²)).
    coeffs_si : ndarray, shape (4,)
        Cubic coefficients, highest power first, ``y ≈ Σ c_k x^k`` with x in m, y in T²/m.
    r2 : float
        Coefficient of determination.
    residuals : ndarray, shape (n,)
        ``y − fit`` (T²/m).
    """

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    coeffs_si: NDArray[np.float64]
    r2: float
    residuals: NDArray[np.float64] = field(repr=False)

    @property
    def coeffs_paper_units(self) -> NDArray[np.float64]:
        """Coefficients in the paper's units (mT²/mm, x in mm), highest power first."""
        powers = np.arange(3, -1, -1)
        return self.coeffs_si / EQ9_UNIT_SI * 1e-3**powers

    def __call__(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Evaluate the cubic at ``x`` (m) of any shape; returns T²/m."""
        return np.polyval(self.coeffs_si, x)


def axial_db2_dx(coil: Coil, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``|∂B̃²/∂x|`` on the axis at 1 A (T²/(m·A²)), analytic, for ``x`` (m) of shape (n,)."""
    f = coil.field_cyl(np.zeros_like(x), x, 1.0)
    return -2.0 * f.b_z * f.dbz_dz


def fit_eq9(coil: Coil | None = None, fit_range: FitRange | None = None) -> CubicFit:
    """Fit a cubic to Eq 8's ``|∂B̃²/∂x|`` along the axis.

    Parameters
    ----------
    coil : Coil, optional
        The coil (default: the paper's, μr = 100).
    fit_range : FitRange, optional
        Where to sample (default 0–30 mm, 301 samples).

    Returns
    -------
    CubicFit
        Coefficients (SI and paper units), R² and residuals.
    """
    coil = coil or Coil()
    fr = fit_range or FitRange()
    x = fr.x
    return fit_cubic(x, axial_db2_dx(coil, x))


def fit_cubic(x: ArrayLike, y: ArrayLike) -> CubicFit:
    """Least-squares cubic through samples (scipy), conditioned by scaling ``x``.

    Parameters
    ----------
    x : array_like, shape (n,)
        Abscissae (m), at least 5 distinct values.
    y : array_like, shape (n,)
        Ordinates (T²/m).

    Returns
    -------
    CubicFit
    """
    x = require_finite_array("x", x)
    y = require_finite_array("y", y)
    require(
        x.ndim == 1 and len(np.unique(x)) >= 5, "x", x, "a 1-D array of at least 5 distinct values"
    )
    require(y.shape == x.shape, "y", y, f"an array of shape {x.shape}")
    scale = float(np.abs(x).max())
    vander = np.vander(x / scale, 4)
    sol, *_ = lstsq(vander, y)
    coeffs = sol / scale ** np.arange(3, -1, -1)
    resid = y - vander @ sol
    r2 = 1.0 - float(np.sum(resid**2) / np.sum((y - y.mean()) ** 2))
    return CubicFit(x=x, y=y, coeffs_si=coeffs, r2=r2, residuals=resid)
