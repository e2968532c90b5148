"""Fig 4 and Eq 9: the cubic fit of ∂B̃²/∂x, the units of Eq 9 and the constant b.

:func:`run` fits Eq 8's ``|∂B̃²/∂x|`` with :func:`magcarrier.physics.eq9_fit.fit_eq9`
and evaluates Eq 8, Eq 9 and ``b`` where the paper does; :func:`section`,
:func:`tables` and :func:`figures` give the report rows (our coefficients beside
:data:`magcarrier.paper.EQ9_COEFFS_PAPER`), the CSV columns and Fig 4 of the
``02_curve_fit`` notebook.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from magcarrier import paper
from magcarrier.physics.coil import Coil
from magcarrier.physics.eq9_fit import CubicFit, FitRange, axial_db2_dx, fit_eq9
from magcarrier.reporting.report import Row
from magcarrier.validation import require

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["Params", "Result", "figures", "run", "section", "tables"]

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
class Result:
    """The fit and the values of Eq 8, Eq 9 and b that the section compares.

    Parameters
    ----------
    params : Params
    fit : CubicFit
        Our cubic (SI: x in m, values in T²/m).
    eq8_at_b : float
        Eq 8's |∂B̃²/∂x| at :data:`magcarrier.paper.B_DISTANCE`, 1 A, T²/m.
    eq9_at_b : float
        The paper's Eq 9 at the same distance, T²/m (Eq 9 read in mT²/mm).
    eq9_root : float
        The smallest positive root of the paper's Eq 9, m (NaN if none in 0–100 mm).
    eq9_mean : float
        Mean of the paper's Eq 9 over ``params.b_mean_range``, T²/m.
    ratio_paper_ours : ndarray, shape (m,)
        The paper's Eq 9 over our cubic at the fit samples where the fit exceeds
        :data:`RATIO_FLOOR` of its maximum (dimensionless).
    ratio_range : tuple of 2 float
        The x range of those samples, m.
    """

    params: Params
    fit: CubicFit
    eq8_at_b: float
    eq9_at_b: float
    eq9_root: float
    eq9_mean: float
    ratio_paper_ours: NDArray[np.float64]
    ratio_range: tuple[float, float]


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
    roots = np.roots(paper.EQ9_COEFFS_PAPER)
    real = np.sort(roots[np.isreal(roots)].real)
    pos = real[(real > 0) & (real < 100)]
    strong = fit(fit.x) > RATIO_FLOOR * np.max(fit(fit.x))  # where the ratio means something
    return Result(
        params=p,
        fit=fit,
        eq8_at_b=float(axial_db2_dx(p.coil, xb)[0]),
        eq9_at_b=float(paper.eq9_paper(paper.B_DISTANCE)),
        eq9_root=float(pos[0] * 1e-3) if pos.size else float("nan"),
        eq9_mean=paper.eq9_mean(*p.b_mean_range),
        ratio_paper_ours=paper.eq9_paper(fit.x[strong]) / fit(fit.x[strong]),
        ratio_range=(float(fit.x[strong][0]), float(fit.x[strong][-1])),
    )


def _notes(res: Result) -> str:
    """Markdown notes, every number from ``res``."""
    u = paper.EQ9_UNIT_SI
    xb = paper.B_DISTANCE * 1e3
    b_lit = paper.B_CONSTANT_PAPER * 1e-6  # mT²/m → T²/m, read literally
    b_mm = paper.b_constant("paper")
    r = res.ratio_paper_ours
    lo, hi = (v * 1e3 for v in res.params.b_mean_range)
    near = abs(b_mm / res.eq9_mean - 1) < 0.05
    verdict = (
        ", so it is most likely that average"
        if near
        else ", so that average does not explain it either"
    )
    return (
        f"**Units of Eq 9 and b.** With B̃ in mT/A and x in mm, Eq 8 gives |∂B̃²/∂x| = {res.eq8_at_b / u:.3g} mT²/mm "
        f"at {xb:g} mm and the paper's polynomial {res.eq9_at_b / u:.3g}: Eq 9 is in **mT²/mm with x in mm** "
        "(1 mT²/mm = 10⁻³ T²/m). Its sign is positive while B̃² falls away from the coil, so it is the magnitude "
        f"(x measured toward the coil, i.e. along the force); its first root at {res.eq9_root * 1e3:.1f} mm shows where "
        f'the paper\'s fit range must have ended. The constant b = {paper.B_CONSTANT_PAPER:.3g} "mT²/m" is '
        f"{b_lit:.3g} T²/m if read literally, {res.eq8_at_b / b_lit:.0f}× below Eq 8 at {xb:g} mm; read in mT²/mm it is "
        f"{b_mm:.3g} T²/m, the order of Eq 9 ({res.eq9_at_b:.3g}) and Eq 8 ({res.eq8_at_b:.3g} T²/m) at {xb:g} mm, matching "
        f"neither ({(b_mm / res.eq9_at_b - 1) * 100:+.0f} % and {(b_mm / res.eq8_at_b - 1) * 100:+.0f} %); it is within "
        f"{abs(b_mm / res.eq9_mean - 1) * 100:.1f} % of the mean of Eq 9 over x = {lo:g}–{hi:g} mm "
        f"({res.eq9_mean:.3g} T²/m){verdict}. "
        f'`magcarrier.paper.b_constant("paper")` returns {b_mm:.3g} T²/m, '
        f'`b_constant("si")` = {paper.b_constant("si"):.4g} T²/m (Eq 8 at {xb:g} mm). The paper\'s Eq 9 is '
        f"{np.min(r):.2f}–{np.max(r):.2f}× our fit over x = {res.ratio_range[0] * 1e3:.0f}–"
        f"{res.ratio_range[1] * 1e3:.0f} mm (median {np.median(r):.2f}; beyond, both approach zero); indexing the loops "
        "from 0 or at mid-turn does not explain it (tests), so the paper probably evaluated Eq 8 with slightly "
        "different inputs; we cannot tell which."
    )


_POWERS = ("x³", "x²", "x", "1")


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


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 4 / Eq 9.

    Parameters
    ----------
    res : Result

    Returns
    -------
    rows : list of Row
        The four coefficients (mT²/mm per mm^k), R², Eq 9 and Eq 8 at 15 mm
        (mT²/mm), the constant ``b`` (T²/m) and the mean of Eq 9 it equals.
    notes : str
        Markdown notes.
    """
    fit, u = res.fit, paper.EQ9_UNIT_SI
    ours = fit.coeffs_paper_units
    xb = paper.B_DISTANCE * 1e3
    fr = res.params.fit_range
    r = res.ratio_paper_ours
    lo, hi = (v * 1e3 for v in res.params.b_mean_range)
    rows = [
        Row("Eq 9", f"coefficient of {n}", float(p), float(o), "mT²/mm per mm^k",
            f"fit of Eq 8 over {fr.start * 1e3:g}–{fr.stop * 1e3:g} mm; the paper's polynomial is {np.min(r):.2f}–{np.max(r):.2f}× ours over {res.ratio_range[0] * 1e3:.0f}–{res.ratio_range[1] * 1e3:.0f} mm (see notes).")
        for n, p, o in zip(_POWERS, paper.EQ9_COEFFS_PAPER, ours, strict=True)
    ]  # fmt: skip
    rows += [
        Row("Fig 4", "R² of the cubic", "not stated", fit.r2, "",
            f"{fit.x.size} samples, {fit.x[0] * 1e3:g}–{fit.x[-1] * 1e3:g} mm; max |residual| {np.abs(fit.residuals).max():.3g} T²/m."),
        Row("Eq 9", f"f({xb:g} mm) from the polynomial", res.eq9_at_b / u, float(fit(np.array([paper.B_DISTANCE]))[0]) / u, "mT²/mm", f"our cubic at {xb:g} mm."),
        Row("Eq 8", f"|∂B̃²/∂x| at {xb:g} mm, 1 A", res.eq9_at_b / u, res.eq8_at_b / u, "mT²/mm",
            f"Eq 8 itself (no fit) vs the paper's polynomial at {xb:g} mm."),
        Row("Eq 27", f"b at {xb:g} mm", paper.b_constant("paper"), paper.b_constant("si"), "T²/m",
            "paper: the printed value read as mT²/mm; ours: Eq 8 at the same distance (`b_constant('si')`)."),
        Row("Eq 27", f"b vs the mean of Eq 9 over {lo:g}–{hi:g} mm", paper.b_constant("paper"), res.eq9_mean, "T²/m",
            f"the paper's b is {abs(paper.b_constant('paper') / res.eq9_mean - 1) * 100:.1f} % from this average of its own Eq 9, and {abs(paper.b_constant('paper') / res.eq9_at_b - 1) * 100:.0f} % from Eq 9 at {xb:g} mm."),
    ]  # fmt: skip
    return rows, _notes(res)


def figures(res: Result) -> dict[str, Figure]:
    """Fig 4: samples, our cubic, the paper's Eq 9 and the residuals.

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict of str to Figure
        ``{"fig04_curve_fit": Figure}``.
    """
    from magcarrier.plotting.curve_fit import plot_fig04_curve_fit

    return {"fig04_curve_fit": plot_fig04_curve_fit(res.fit, paper.EQ9_COEFFS_PAPER)}
