"""Fig 4 and Eq 9: the cubic fit of ∂B̃²/∂x — tables and report rows.

The fit itself is :func:`magcarrier.physics.eq9_fit.fit_eq9`; :func:`tables` gives the CSV
columns and :func:`section` the report rows and notes of the ``02_curve_fit``
notebook (our coefficients beside :data:`magcarrier.paper.EQ9_COEFFS_PAPER`, the
value at 15 mm and the constant ``b``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from magcarrier import paper
from magcarrier.physics.coil import Coil
from magcarrier.physics.eq9_fit import CubicFit, axial_db2_dx
from magcarrier.reporting.report import Row

__all__ = ["NOTES", "section", "tables"]

NOTES = (
    "**Units of Eq 9 and b.** With B̃ in mT/A and x in mm, Eq 8 gives |∂B̃²/∂x| = 1.88×10⁴ mT²/mm at 15 mm and the "
    "paper's polynomial 2.32×10⁴: Eq 9 is in **mT²/mm with x in mm** (1 mT²/mm = 10⁻³ T²/m). Its sign is positive "
    "while B̃² falls away from the coil, so it is the magnitude (x measured toward the coil, i.e. along the force); "
    'its root at 30.4 mm shows the fit range ended near 30 mm, which we use. The constant b = 0.28×10⁵ "mT²/m" is '
    "a thousandth of both if read literally (0.028 T²/m); read in mT²/mm it is 28 T²/m, the order of Eq 9 (23.2) "
    "and Eq 8 (18.8) at 15 mm, though it matches neither (it may be an average over x near 15 mm). "
    '`magcarrier.paper.b_constant("paper")` returns 28 T²/m; the model carries `b_constant("si")` = 18.80 T²/m. '
    "A uniform factor ≈ 1.2 between Eq 9 and our fit remains: indexing the loops from 0 or at mid-turn changes it by "
    "at most ~10 %, so the paper probably evaluated Eq 8 with slightly different inputs; we cannot tell which."
)

_POWERS = ("x³", "x²", "x", "1")


def tables(fit: CubicFit) -> dict[str, dict[str, NDArray]]:
    """CSV columns behind Fig 4: the samples with fit and residual, and the coefficients.

    Parameters
    ----------
    fit : CubicFit
        Our Eq 9 fit (SI: x in m, values in T²/m).

    Returns
    -------
    dict
        ``{"fig04_samples": ..., "eq9_coefficients": ...}`` (x in mm, T²/m; the
        coefficients in the paper's mT²/mm per mm^k and in SI).
    """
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


def section(fit: CubicFit, coil: Coil | None = None) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 4 / Eq 9.

    Parameters
    ----------
    fit : CubicFit
        Our Eq 9 fit.
    coil : Coil, optional
        The coil the fit was made for (default ``Coil()``), for Eq 8 at 15 mm.

    Returns
    -------
    rows : list of Row
        The four coefficients (mT²/mm per mm^k), R², f(15 mm) and Eq 8 at 15 mm
        (mT²/mm), the constant ``b`` (T²/m).
    notes : str
        Markdown notes.
    """
    coil = Coil() if coil is None else coil
    ours = fit.coeffs_paper_units
    x15 = np.array([paper.B_DISTANCE])
    eq8_15 = float(axial_db2_dx(coil, x15)[0])  # T²/m
    paper15 = paper.eq9_paper(paper.B_DISTANCE) / paper.EQ9_UNIT_SI
    rows = [
        Row("Eq 9", f"coefficient of {n}", float(p), float(o), "mT²/mm per mm^k",
            "fit of Eq 8 over 0–30 mm; same shape, the paper ≈ 1.2–1.26× ours throughout (cause unknown: not the loop indexing, see notes).")
        for n, p, o in zip(_POWERS, paper.EQ9_COEFFS_PAPER, ours, strict=True)
    ]  # fmt: skip
    rows += [
        Row("Fig 4", "R² of the cubic", "not stated", fit.r2, "",
            f"{fit.x.size} samples, {fit.x[0] * 1e3:g}–{fit.x[-1] * 1e3:g} mm; max |residual| {np.abs(fit.residuals).max():.3g} T²/m."),
        Row("Eq 9", "f(15 mm) from the polynomial", paper15, float(fit(x15)[0]) / paper.EQ9_UNIT_SI, "mT²/mm", "our cubic at 15 mm."),
        Row("Eq 8", "|∂B̃²/∂x| at 15 mm, 1 A", paper15, eq8_15 / paper.EQ9_UNIT_SI, "mT²/mm",
            "Eq 8 itself (no fit) vs the paper's polynomial at 15 mm: 1.88×10⁴ vs 2.32×10⁴."),
        Row("Eq 27", "b at 15 mm", paper.b_constant("paper"), paper.b_constant("si"), "T²/m",
            "paper: 0.28×10⁵ printed as mT²/m, read as mT²/mm (= 28 T²/m); ours: Eq 8 at 15 mm (B_CONSTANT_SI), carried through the model."),
    ]  # fmt: skip
    return rows, NOTES
