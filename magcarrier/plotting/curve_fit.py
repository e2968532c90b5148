"""Fig 4: the cubic fit of ∂B̃²/∂x (Eq 9) beside the paper's polynomial.

Inputs are SI; axes in mm and mT²/mm.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from magcarrier.physics.eq9_fit import CubicFit

__all__ = ["plot_fig04_curve_fit"]


def plot_fig04_curve_fit(fit: CubicFit, paper_coeffs: Sequence[float]) -> Figure:
    """Fig 4: Eq 8 samples of ``|∂B̃²/∂x|``, our cubic, the paper's Eq 9, and residuals.

    Parameters
    ----------
    fit : CubicFit
        Our fit (SI).
    paper_coeffs : sequence of 4 float
        Eq 9 as printed (mT²/mm, x in mm), highest power first.
    """
    xm = fit.x * 1e3
    fig, ax = plt.subplots(
        2, 1, figsize=(6.5, 5.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    ax[0].plot(xm, fit.y * 1e3, "k.", ms=3, label="Eq 8 (1 A)")
    ax[0].plot(xm, fit(fit.x) * 1e3, "C0-", label="our cubic")
    ax[0].plot(xm, np.polyval(paper_coeffs, xm), "C3--", label="paper Eq 9")
    ax[0].set(ylabel="|∂B̃²/∂x| (mT²/mm)", title=f"Fig 4: cubic fit, R² = {fit.r2:.4f}")
    ax[0].legend()
    ax[0].grid(alpha=0.3)
    ax[1].plot(xm, fit.residuals * 1e3, "C0-")
    ax[1].set(xlabel="x (mm)", ylabel="residual (mT²/mm)")
    ax[1].grid(alpha=0.3)
    fig.tight_layout()
    return fig
