"""Report section of Fig 3 (:mod:`magcarrier.experiments.coil_field`): rows, notes, figure."""

from __future__ import annotations

from typing import TYPE_CHECKING

from magcarrier.experiments.coil_field import Result
from magcarrier.paper import B_DISTANCE
from magcarrier.physics.coil import Coil
from magcarrier.reporting.claims import judge
from magcarrier.reporting.report import Row

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["EQ8_ATOL", "figures", "section"]

EQ8_ATOL = 1e-9
"""Agreement of the exact loop field with Eq 8 on the axis (relative): the two are the same
sum of the same loops there, so anything above round-off would be a bug."""


_FIGURE_ONLY = "read from figure only"
"""The paper cell of Fig 3's rows: the paper plots the field and states no value."""


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 3.

    Parameters
    ----------
    res : Result

    Returns
    -------
    rows : list of Row
        Field at the face and at 15 mm (mT), its gradients (T/m, T²/m), the deviations.
    notes : str
        Markdown notes.
    """
    current = res.current
    rows = [
        Row(
            "Fig 3A",
            f"B at the coil face, {current:g} A",
            _FIGURE_ONLY,
            res.b_face * 1e3,
            "mT",
            f"Eq 8 with μr = {res.coil.core_factor:g}; compare what a steel-cored coil of this size makes (fig04b core table).",
            judge(_FIGURE_ONLY, res.b_face * 1e3),
        ),
        Row(
            "Fig 3A",
            f"B at {B_DISTANCE * 1e3:g} mm, {current:g} A",
            _FIGURE_ONLY,
            res.b_at_distance * 1e3,
            "mT",
            f"Eq 8, μr = {res.coil.core_factor:g}.",
            judge(_FIGURE_ONLY, res.b_at_distance * 1e3),
        ),
        Row(
            "Fig 3B",
            f"∂B/∂x at {B_DISTANCE * 1e3:g} mm, {current:g} A",
            _FIGURE_ONLY,
            res.dbz_dz_at_distance,
            "T/m",
            "negative: B falls away from the coil.",
            judge(_FIGURE_ONLY, res.dbz_dz_at_distance),
        ),
        Row(
            "Fig 3C",
            f"∂(B²)/∂x at {B_DISTANCE * 1e3:g} mm, {current:g} A",
            _FIGURE_ONLY,
            res.db2_dz_at_distance,
            "T²/m",
            f"= {current**2:.3g} × the 1 A value of fig04 (B² ∝ I²).",
            judge(_FIGURE_ONLY, res.db2_dz_at_distance),
        ),
        Row(
            "Eq 8",
            "max |Coil.field − Eq 8| / Eq 8 on the axis",
            0.0,
            res.axis_dev,
            "",
            "the exact off-axis loop model reduces to Eq 8 on the axis; vs magpylib ≤ 1e-6 (tests, bench).",
            judge(0.0, res.axis_dev, atol=EQ8_ATOL),
        ),
        Row(
            "option",
            f"max |B_sheets − B_loops| / |B_loops| over the {2 * res.reservoir_half * 1e3:g}×{2 * res.reservoir_half * 1e3:g} mm reservoir",
            "—",
            res.sheet_dev,
            "",
            f"continuous winding pack (one thin-solenoid closed form per layer, `Coil.field_sheets`) vs the {res.coil.turns:,} discrete loops.",
            judge(None, res.sheet_dev),
        ),
    ]
    return rows, _notes(res.coil)


def _notes(coil: Coil) -> str:
    """Markdown notes of the section, with the winding's numbers taken from ``coil``."""
    r, d = coil.loop_radii, coil.loop_depths
    return (
        "Eq 8 is implemented exactly as printed: r_s = r_i and i, j counted from 1, i.e. loops of radius r_i + j·d_w "
        f"(j = 1…{coil.n_radial}, {r[0] * 1e3:.1f}–{r[-1] * 1e3:.1f} mm) at depths i·d_w (i = 1…{coil.n_axial}, "
        f"{d[0] * 1e3:.1f}–{d[-1] * 1e3:.0f} mm) behind the face, each the on-axis field μ0 I R²/(2 (R² + z²)^{{3/2}}) of "
        f"one loop, times μr = {coil.core_factor:g}: the per-loop factor is right, nothing is missing. The paper states "
        "no values for Fig 3, so the rows give ours only. Off the axis `Coil.field` sums the exact elliptic-integral "
        f"fields of the same {coil.turns:,} loops (scipy.special.ellipk/ellipe) times the same core factor."
    )


def figures(res: Result) -> dict[str, Figure]:
    """Fig 3 A–C on the axis: ``{"fig03_axial_field": Figure}``."""
    from magcarrier.plotting.coil_field import plot_fig03_axial_field

    return {
        "fig03_axial_field": plot_fig03_axial_field(res.z, res.b_exact, res.dbz_dz, res.current)
    }
