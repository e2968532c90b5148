"""Fig 3: the field of one coil on its axis (Eq 8).

:func:`run` evaluates Eq 8 and the exact loop model on the axis and the
current-sheet option over the reservoir; :func:`section`, :func:`tables` and
:func:`figures` give the report rows, the CSV columns and the figure of the
``01_coil_field`` notebook (the shape of :mod:`magcarrier.experiments`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from magcarrier.paper import B_DISTANCE, FIG3_CURRENT
from magcarrier.physics.coil import Coil
from magcarrier.physics.coil_array import CoilArray, plane_grid
from magcarrier.reporting.report import Row
from magcarrier.validation import require_int, require_positive

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["Params", "Result", "figures", "run", "section", "tables"]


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


@dataclass(frozen=True)
class Params:
    """Inputs of the Fig 3 computation.

    Parameters
    ----------
    coil : Coil
        The coil evaluated (default: the paper's coil).
    current : float
        Coil current, A (> 0; Fig 3 uses :data:`magcarrier.paper.FIG3_CURRENT`).
    z_max : float
        Largest distance from the face, m (> 0).
    n_axis : int
        Samples on the axis (≥ 2).
    n_grid : int
        Grid points per side over the reservoir (≥ 2).
    reservoir_half : float
        Half-width of the reservoir grid, m (> 0).

    Raises
    ------
    ParameterError
        When a parameter is out of range.
    """

    coil: Coil = field(default_factory=Coil)
    current: float = FIG3_CURRENT
    z_max: float = 50e-3
    n_axis: int = 501
    n_grid: int = 101
    reservoir_half: float = 5e-3

    def __post_init__(self) -> None:
        require_positive("current", self.current)
        require_positive("z_max", self.z_max)
        require_int("n_axis", self.n_axis, minimum=2)
        require_int("n_grid", self.n_grid, minimum=2)
        require_positive("reservoir_half", self.reservoir_half)


@dataclass(frozen=True)
class Result:
    """Axial field of one coil, Eq 8 beside the exact loop sum.

    Parameters
    ----------
    coil : Coil
        The coil evaluated.
    current : float
        Coil current, A.
    z : ndarray, shape (n,)
        Distance from the coil face along the axis, m.
    b_exact : ndarray, shape (n,)
        Axial field of the exact loop model, T.
    dbz_dz : ndarray, shape (n,)
        Its derivative along the axis, away from the coil, T/m.
    b_eq8 : ndarray, shape (n,)
        Eq 8 as printed, T.
    axis_dev : float
        max |B_exact − B_eq8| / B_eq8 on the axis (dimensionless).
    sheet_dev : float
        max |B_sheets − B_loops| / |B_loops| over the reservoir (dimensionless).
    reservoir_half : float
        Half-width of the reservoir grid that ``sheet_dev`` covers, m.
    """

    coil: Coil
    current: float
    z: NDArray[np.float64]
    b_exact: NDArray[np.float64]
    dbz_dz: NDArray[np.float64]
    b_eq8: NDArray[np.float64]
    axis_dev: float
    sheet_dev: float
    reservoir_half: float


def run(params: Params | None = None) -> Result:
    """Evaluate the coil on its axis (Eq 8 and exact) and the sheet option over the reservoir.

    Parameters
    ----------
    params : Params, optional
        Default ``Params()`` (the paper's coil at 0.8 A).

    Returns
    -------
    Result

    Examples
    --------
    >>> res = run(Params(n_axis=11, n_grid=5))
    >>> res.axis_dev < 1e-12
    True
    """
    p = Params() if params is None else params
    coil, current, reservoir_half, n_grid = p.coil, p.current, p.reservoir_half, p.n_grid
    z = np.linspace(0.0, p.z_max, p.n_axis)
    f = coil.field_cyl(np.zeros_like(z), z, current)  # exact loop field on the axis
    b_eq8 = coil.axial_field(z, current)
    axis_dev = float(np.max(np.abs(f.b_z - b_eq8) / b_eq8))
    # continuous winding-pack option (one current sheet per layer) vs the loops, over the reservoir
    _, grid_pts = plane_grid(reservoir_half, n_grid)
    local = CoilArray(coil=coil).to_coil_frame(grid_pts)[0]
    b_loops = coil.field(local, current)
    sheet_dev = float(
        np.max(
            np.linalg.norm(coil.field_sheets(local, current) - b_loops, axis=-1)
            / np.linalg.norm(b_loops, axis=-1)
        )
    )
    return Result(
        coil, float(current), z, f.b_z, f.dbz_dz, b_eq8, axis_dev, sheet_dev, float(reservoir_half)
    )


def tables(res: Result) -> dict[str, dict[str, NDArray[np.float64]]]:
    """CSV columns behind Fig 3 (mm, mT, T/m, T²/m).

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict
        ``{"fig03_axial_field": columns}``.
    """
    return {
        "fig03_axial_field": {
            "x_mm": res.z * 1e3,
            "B_eq8_mT": res.b_eq8 * 1e3,
            "B_exact_mT": res.b_exact * 1e3,
            "dB_dx_T_per_m": res.dbz_dz,
            "dB2_dx_T2_per_m": 2 * res.b_exact * res.dbz_dz,
        }
    }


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
    at = res.coil.field_cyl(np.zeros(2), np.array([0.0, B_DISTANCE]), current)
    rows = [
        Row(
            "Fig 3A",
            f"B at the coil face, {current:g} A",
            "read from figure only",
            float(at.b_z[0] * 1e3),
            "mT",
            f"Eq 8 with μr = {res.coil.core_factor:g}; compare what a steel-cored coil of this size makes (fig04b core table).",
        ),
        Row(
            "Fig 3A",
            f"B at {B_DISTANCE * 1e3:g} mm, {current:g} A",
            "read from figure only",
            float(at.b_z[1] * 1e3),
            "mT",
            f"Eq 8, μr = {res.coil.core_factor:g}.",
        ),
        Row(
            "Fig 3B",
            f"∂B/∂x at {B_DISTANCE * 1e3:g} mm, {current:g} A",
            "read from figure only",
            float(at.dbz_dz[1]),
            "T/m",
            "negative: B falls away from the coil.",
        ),
        Row(
            "Fig 3C",
            f"∂(B²)/∂x at {B_DISTANCE * 1e3:g} mm, {current:g} A",
            "read from figure only",
            float(2 * at.b_z[1] * at.dbz_dz[1]),
            "T²/m",
            f"= {current**2:.3g} × the 1 A value of fig04 (B² ∝ I²).",
        ),
        Row(
            "Eq 8",
            "max |Coil.field − Eq 8| / Eq 8 on the axis",
            0.0,
            res.axis_dev,
            "",
            "the exact off-axis loop model reduces to Eq 8 on the axis; vs magpylib ≤ 1e-6 (tests, bench).",
        ),
        Row(
            "option",
            f"max |B_sheets − B_loops| / |B_loops| over the {2 * res.reservoir_half * 1e3:g}×{2 * res.reservoir_half * 1e3:g} mm reservoir",
            "—",
            res.sheet_dev,
            "",
            f"continuous winding pack (one thin-solenoid closed form per layer, `Coil.field_sheets`) vs the {res.coil.turns:,} discrete loops.",
        ),
    ]
    return rows, _notes(res.coil)


def figures(res: Result) -> dict[str, Figure]:
    """Fig 3 A–C.

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict of str to Figure
        ``{"fig03_axial_field": Figure}``.
    """
    from magcarrier.plotting.coil_field import plot_fig03_axial_field

    return {
        "fig03_axial_field": plot_fig03_axial_field(res.z, res.b_exact, res.dbz_dz, res.current)
    }
