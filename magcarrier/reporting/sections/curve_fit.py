"""Report section of Fig 4 / Eq 9 (:mod:`magcarrier.experiments.curve_fit`): rows, notes, figure."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from magcarrier import paper
from magcarrier.experiments.curve_fit import Result
from magcarrier.physics.coil import Coil
from magcarrier.reporting.claims import Claim, judge
from magcarrier.reporting.report import Row

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["figures", "section"]

_POWERS = ("x³", "x²", "x", "1")
"""The terms of the cubic, highest power first (the order of the paper's coefficients)."""

COEFF_RTOL = 0.10
"""Agreement of a coefficient: the paper states neither the range nor the sampling of its
fit, and fit ranges ending at 25–32 mm move our x³ coefficient by up to 10 %."""

VALUE_RTOL = 0.05
"""Agreement of ∂B̃²/∂x at one point: a cubic fitted over 0–30 mm departs from Eq 8 by 3 %
at 15 mm (ours), so a value is compared at ±5 %."""

B_RTOL = 0.5 * 0.01e5 / paper.B_CONSTANT_PAPER
"""Agreement with b: half a unit in the last digit of the printed 0.28×10⁵ (±1.8 %)."""

CORE_RTOL = 0.5
"""Agreement with the paper's core factor: it says μr is "around 100", one significant
digit (±50 %)."""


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
    b_paper = paper.b_constant("paper")
    sc = res.eq9_scale
    mu_paper = Coil().core_factor  # the default coil is the paper's: μr "around 100"
    rows = [
        Row("Eq 9", f"coefficient of {n}", float(p), float(o), "mT²/mm per mm^k",
            f"fit of Eq 8 over {fr.start * 1e3:g}–{fr.stop * 1e3:g} mm; the paper's polynomial is {np.min(r):.2f}–{np.max(r):.2f}× ours over {res.ratio_range[0] * 1e3:.0f}–{res.ratio_range[1] * 1e3:.0f} mm (see notes).",
            judge(float(p), float(o), rtol=COEFF_RTOL))
        for n, p, o in zip(_POWERS, paper.EQ9_COEFFS_PAPER, ours, strict=True)
    ]  # fmt: skip
    rows += [
        Row("Fig 4", "R² of the cubic", "not stated", fit.r2, "",
            f"{fit.x.size} samples, {fit.x[0] * 1e3:g}–{fit.x[-1] * 1e3:g} mm; max |residual| {np.abs(fit.residuals).max():.3g} T²/m.",
            judge(None, fit.r2)),
        Row("Eq 9", f"f({xb:g} mm) from the polynomial", res.eq9_at_b / u, res.fit_at_b / u, "mT²/mm", f"our cubic at {xb:g} mm.",
            judge(res.eq9_at_b / u, res.fit_at_b / u, rtol=VALUE_RTOL)),
        Row("Eq 8", f"|∂B̃²/∂x| at {xb:g} mm, 1 A", res.eq9_at_b / u, res.eq8_at_b / u, "mT²/mm",
            f"Eq 8 itself (no fit) vs the paper's polynomial at {xb:g} mm.",
            judge(res.eq9_at_b / u, res.eq8_at_b / u, rtol=VALUE_RTOL)),
        Row("Eq 9", "core factor at which Eq 8 gives the paper's Eq 9 (μr·√s)", mu_paper, res.core_factor_equivalent, "",
            f"s = {sc.scale:.4g} from the fit paper ≈ s·ours + c over {fr.start * 1e3:g}–{fr.stop * 1e3:g} mm (residual {sc.rms_rel * 100:.2g} % rms); "
            f"∂B̃²/∂x ∝ μr^{res.db2_core_exponent:.3g} in the model.",
            judge(mu_paper, res.core_factor_equivalent, rtol=CORE_RTOL,
                  fitted="the scale s of our cubic, to the paper's Eq 9")),
        Row("Eq 27", f"b at {xb:g} mm", b_paper, paper.b_constant("si"), "T²/m",
            "paper: the printed value read as mT²/mm; ours: Eq 8 at the same distance (`b_constant('si')`).",
            judge(b_paper, paper.b_constant("si"), rtol=B_RTOL)),
        Row("Eq 27", f"b vs the mean of Eq 9 over {lo:g}–{hi:g} mm", b_paper, res.eq9_mean, "T²/m",
            f"the paper's b is {abs(b_paper / res.eq9_mean - 1) * 100:.1f} % from this average of its own Eq 9, and {abs(b_paper / res.eq9_at_b - 1) * 100:.0f} % from Eq 9 at {xb:g} mm.",
            _b_mean_claim(res)),
    ]  # fmt: skip
    return rows, _notes(res)


def _b_mean_claim(res: Result) -> Claim:
    """Whether the paper's b is the mean of its own Eq 9 over ``params.b_mean_range``, to
    the rounding of the printed b (:data:`B_RTOL`)."""
    return judge(paper.b_constant("paper"), res.eq9_mean, rtol=B_RTOL)


def _notes(res: Result) -> str:
    """Markdown notes, every number from ``res``."""
    u = paper.EQ9_UNIT_SI
    xb = paper.B_DISTANCE * 1e3
    b_lit = paper.B_CONSTANT_PAPER * 1e-6  # mT²/m → T²/m, read literally
    b_mm = paper.b_constant("paper")
    r = res.ratio_paper_ours
    lo, hi = (v * 1e3 for v in res.params.b_mean_range)
    fr = res.params.fit_range
    # the sentence follows the row's claim: b is that average to the printed rounding
    near = _b_mean_claim(res).status == "reproduced"
    verdict = (
        f", within the ±{B_RTOL * 100:.1f} % its two printed digits allow: it is that average"
        if near
        else f", beyond the ±{B_RTOL * 100:.1f} % its two printed digits allow: close to that "
        "average, not exactly it"
    )
    sc = res.eq9_scale
    one_input = sc.rms_rel <= res.fit_rms_rel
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
        f"{res.ratio_range[1] * 1e3:.0f} mm (median {np.median(r):.2f}; beyond, both approach zero). "
        f"**One scale.** The least-squares fit paper(x) ≈ s·ours(x) + c over the fitted {fr.start * 1e3:g}–"
        f"{fr.stop * 1e3:g} mm gives s = {sc.scale:.4g} and c = {sc.shift / u:.3g} mT²/mm "
        f"({sc.shift / paper.eq9_paper(0.0) * 100:+.2g} % of the paper's value at the face), leaving "
        f"{sc.rms_rel * 100:.2g} % rms of the paper's values"
        + (
            f", less than our own cubic's {res.fit_rms_rel * 100:.2g} % misfit of Eq 8: the paper's polynomial "
            "is ours times one constant, as one input multiplying Eq 8 would make it. In the model ∂B̃²/∂x ∝ "
            f"μr^{res.db2_core_exponent:.3g}, so that input is a field {res.field_factor:.4g}× ours: a core factor "
            f"μr = {res.core_factor_equivalent:.4g} instead of {res.params.coil.core_factor:g} (the paper says "
            f'"around 100"), or a current {res.field_factor:.4g}× the one stated.'
            if one_input
            else f", more than our own cubic's {res.fit_rms_rel * 100:.2g} % misfit of Eq 8: one input "
            "multiplying Eq 8 does not explain the difference."
        )
    )


def figures(res: Result) -> dict[str, Figure]:
    """Fig 4, samples, our cubic, the paper's Eq 9 and the residuals: ``{"fig04_curve_fit": Fig}``."""
    from magcarrier.plotting.curve_fit import plot_fig04_curve_fit

    return {"fig04_curve_fit": plot_fig04_curve_fit(res.fit, paper.EQ9_COEFFS_PAPER)}
