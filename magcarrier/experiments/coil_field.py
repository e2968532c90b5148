"""Fig 3: the field of one coil on its axis (Eq 8).

:func:`run` evaluates Eq 8 and the exact loop model on the axis, at the coil face and at
the paper's 15 mm, and the current-sheet option over the reservoir; :func:`tables` gives
the CSV columns of the ``01_coil_field`` notebook (the shape of
:mod:`magcarrier.experiments`). Its report rows, notes and figure are
:mod:`magcarrier.reporting.sections.coil_field`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from magcarrier.experiments.params import check_fields
from magcarrier.paper import B_DISTANCE, FIG3_CURRENT
from magcarrier.physics.coil import Coil
from magcarrier.physics.coil_array import CoilArray, plane_grid

__all__ = ["Params", "Result", "run", "tables"]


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
        check_fields(
            self,
            positive=("current", "z_max", "reservoir_half"),
            counts={"n_axis": 2, "n_grid": 2},
        )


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
        ``max |B_exact − B_eq8| / B_eq8`` on the axis (dimensionless).
    sheet_dev : float
        ``max |B_sheets − B_loops| / |B_loops|`` over the reservoir (dimensionless).
    reservoir_half : float
        Half-width of the reservoir grid that ``sheet_dev`` covers, m.
    b_face : float
        Axial field at the coil face (exact loop model), T.
    b_at_distance : float
        The same at :data:`magcarrier.paper.B_DISTANCE` from the face, T.
    dbz_dz_at_distance : float
        Its derivative along the axis there, away from the coil, T/m.
    db2_dz_at_distance : float
        ``∂(B²)/∂x = 2 B ∂B/∂x`` there, T²/m.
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
    b_face: float
    b_at_distance: float
    dbz_dz_at_distance: float
    db2_dz_at_distance: float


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
    # the face and the paper's 15 mm (where Fig 3's values are read) exactly, not from the
    # sampled axis, which need not contain them
    at = coil.field_cyl(np.zeros(2), np.array([0.0, B_DISTANCE]), current)
    return Result(
        coil,
        float(current),
        z,
        f.b_z,
        f.dbz_dz,
        b_eq8,
        axis_dev,
        sheet_dev,
        float(reservoir_half),
        b_face=float(at.b_z[0]),
        b_at_distance=float(at.b_z[1]),
        dbz_dz_at_distance=float(at.dbz_dz[1]),
        db2_dz_at_distance=float(2 * at.b_z[1] * at.dbz_dz[1]),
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
