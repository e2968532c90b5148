"""Fig 3: the field of one coil on its axis (Eq 8) — computation, table and report rows.

:func:`run` evaluates Eq 8 and the exact loop model on the axis and the
current-sheet option over the reservoir; :func:`tables` gives the CSV columns and
:func:`section` the report rows and notes of the ``01_coil_field`` notebook.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from magcarrier.paper import B_DISTANCE
from magcarrier.physics.coil import Coil
from magcarrier.physics.coil_array import CoilArray, plane_grid
from magcarrier.reporting.report import Row
from magcarrier.validation import require_int, require_positive

__all__ = ["CoilFieldResult", "run", "section", "tables"]

NOTES = (
    "Eq 8 is implemented exactly as printed: r_s = r_i and i, j counted from 1, i.e. loops of radius r_i + j·d_w "
    "(j = 1…14, 10.7–19.8 mm) at depths i·d_w (i = 1…100, 0.7–70 mm) behind the face, each the on-axis field "
    "μ0 I R²/(2 (R² + z²)^{3/2}) of one loop, times μr = 100 — the per-loop factor is right, nothing is missing. "
    "The paper states no values for Fig 3, so the rows give ours only. Off the axis `Coil.field` sums the exact "
    "elliptic-integral fields of the same 1,400 loops (scipy.special.ellipk/ellipe) times the same core factor."
)


@dataclass(frozen=True)
class CoilFieldResult:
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
        max |B_sheets − B_loops| / |B_loops| over the 10 × 10 mm reservoir (dimensionless).
    """

    coil: Coil
    current: float
    z: NDArray[np.float64]
    b_exact: NDArray[np.float64]
    dbz_dz: NDArray[np.float64]
    b_eq8: NDArray[np.float64]
    axis_dev: float
    sheet_dev: float


def run(
    coil: Coil | None = None,
    *,
    current: float = 0.8,
    z_max: float = 50e-3,
    n_axis: int = 501,
    n_grid: int = 101,
    reservoir_half: float = 5e-3,
) -> CoilFieldResult:
    """Evaluate the coil on its axis (Eq 8 and exact) and the sheet option over the reservoir.

    Parameters
    ----------
    coil : Coil, optional
        Default: the paper's coil ``Coil()``.
    current : float
        Coil current, A (> 0; Fig 3 uses 0.8 A).
    z_max : float
        Largest distance from the face, m (> 0).
    n_axis : int
        Samples on the axis (≥ 2).
    n_grid : int
        Grid points per side over the reservoir (≥ 2).
    reservoir_half : float
        Half-width of the reservoir grid, m (> 0).

    Returns
    -------
    CoilFieldResult

    Raises
    ------
    ParameterError
        When a parameter is out of range.
    """
    require_positive("current", current)
    require_positive("z_max", z_max)
    require_int("n_axis", n_axis, minimum=2)
    require_int("n_grid", n_grid, minimum=2)
    require_positive("reservoir_half", reservoir_half)
    coil = Coil() if coil is None else coil
    z = np.linspace(0.0, z_max, n_axis)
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
    return CoilFieldResult(coil, float(current), z, f.b_z, f.dbz_dz, b_eq8, axis_dev, sheet_dev)


def tables(res: CoilFieldResult) -> dict[str, dict[str, NDArray[np.float64]]]:
    """CSV columns behind Fig 3 (mm, mT, T/m, T²/m).

    Parameters
    ----------
    res : CoilFieldResult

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


def section(res: CoilFieldResult) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 3.

    Parameters
    ----------
    res : CoilFieldResult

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
            "Eq 8 with μr = 100: over 0.9 T at the face, far above what a steel-cored coil of this size makes at 0.8 A (see fig04b core table).",
        ),
        Row(
            "Fig 3A",
            f"B at 15 mm, {current:g} A",
            "read from figure only",
            float(at.b_z[1] * 1e3),
            "mT",
            "Eq 8, μr = 100.",
        ),
        Row(
            "Fig 3B",
            f"∂B/∂x at 15 mm, {current:g} A",
            "read from figure only",
            float(at.dbz_dz[1]),
            "T/m",
            "negative: B falls away from the coil.",
        ),
        Row(
            "Fig 3C",
            f"∂(B²)/∂x at 15 mm, {current:g} A",
            "read from figure only",
            float(2 * at.b_z[1] * at.dbz_dz[1]),
            "T²/m",
            "= 0.64 × the 1 A value of fig04 (B² ∝ I²).",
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
            "max |B_sheets − B_loops| / |B_loops| over the 10×10 mm reservoir",
            "—",
            res.sheet_dev,
            "",
            "continuous winding pack (one thin-solenoid closed form per layer, `Coil.field_sheets`) vs the 1,400 discrete loops.",
        ),
    ]
    return rows, NOTES
