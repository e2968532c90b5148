"""Four-coil field, ∇B² and speed maps; the paper's force model (Eq 10) vs the exact one; the core factor.

:func:`run` computes everything the ``03_force_maps`` notebook shows (from
:mod:`magcarrier.physics.coil_array`, :mod:`magcarrier.physics.actuation` and
:mod:`magcarrier.physics.iron_core`); :func:`tables` gives its CSV columns. Its report
rows, notes and figures are :mod:`magcarrier.reporting.sections.force_maps`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from magcarrier import paper
from magcarrier.experiments.params import check_fields
from magcarrier.physics.actuation import paper_model_force
from magcarrier.physics.coil import Coil
from magcarrier.physics.coil_array import CoilArray, plane_grid
from magcarrier.physics.eq9_fit import axial_db2_dx
from magcarrier.physics.iron_core import CoreModel
from magcarrier.physics.loops import grad_b2_from
from magcarrier.physics.particle import Particle
from magcarrier.validation import require

__all__ = [
    "CASES",
    "MAP_CASE",
    "CoreRow",
    "Params",
    "PlaneMap",
    "Result",
    "run",
    "tables",
]

CASES: dict[str, tuple[float, float, float, float]] = {
    "+x at 1 A": (1.0, 0.0, 0.0, 0.0),
    "+x and +y at 1 A": (1.0, 0.0, 1.0, 0.0),
    "+x 1 A, −x 0.5 A": (1.0, 0.5, 0.0, 0.0),
}
"""Coil currents (A, order +x, −x, +y, −y) of the compared cases."""

MAP_CASE = "+x and +y at 1 A"
"""The case drawn in the plane maps."""


@dataclass(frozen=True)
class PlaneMap:
    """Field, ∇B² and terminal speed of :data:`MAP_CASE` on a square grid in the water plane.

    Parameters
    ----------
    grid : ndarray, shape (n,)
        Grid coordinates along x and y, m.
    b : ndarray, shape (n, n, 3)
        Field, T.
    grad_b2 : ndarray, shape (n, n, 2)
        In-plane ∇(B²), T²/m.
    speed : ndarray, shape (n, n)
        Terminal speed of the particle, m/s.
    """

    grid: NDArray[np.float64]
    b: NDArray[np.float64]
    grad_b2: NDArray[np.float64]
    speed: NDArray[np.float64]


@dataclass(frozen=True)
class CoreRow:
    """Force and speed at the centre with one coil on, for one core model.

    Parameters
    ----------
    core : str
        Core model name.
    current : float
        Coil current, A.
    db2_dx : float
        ``|∂B̃²/∂x|`` at 15 mm per A², T²/(m·A²).
    force : float
        Force on the particle, N.
    speed : float
        Terminal speed, m/s.
    reynolds : float
        Particle Reynolds number at that speed.
    """

    core: str
    current: float
    db2_dx: float
    force: float
    speed: float
    reynolds: float


@dataclass(frozen=True)
class Params:
    """Inputs of the force-map computation.

    Parameters
    ----------
    array : CoilArray
        The four coils (default: the paper's, μr = 100).
    particle : Particle
        The particle (default ``Particle()``).
    reservoir_half, roi_half : float
        Half-widths of the reservoir and ROI grids, m (> 0, ``roi_half <= reservoir_half``).
    n : int
        Grid points per side (≥ 2).
    n_core : int
        Samples of the core-factor profile (≥ 2).
    core_z_max : float
        Farthest distance of the core-factor profile, m (> 0).

    Raises
    ------
    ParameterError
        When a parameter is out of range.
    """

    array: CoilArray = field(default_factory=CoilArray)
    particle: Particle = field(default_factory=Particle)
    reservoir_half: float = 5e-3
    roi_half: float = 1.5e-3
    n: int = 101
    n_core: int = 161
    core_z_max: float = 40e-3

    def __post_init__(self) -> None:
        check_fields(
            self,
            positive=("reservoir_half", "roi_half", "core_z_max"),
            counts={"n": 2, "n_core": 2},
        )
        require(
            self.roi_half <= self.reservoir_half,
            "roi_half",
            self.roi_half,
            f"<= reservoir_half ({self.reservoir_half:g})",
        )


@dataclass(frozen=True)
class Result:
    """Everything the ``03_force_maps`` notebook reports.

    Parameters
    ----------
    params : Params
    particle : Particle
    maps : dict of str to PlaneMap
        ``"reservoir"`` and ``"roi"`` maps of :data:`MAP_CASE`.
    departure : dict of (str, str) to (float, float)
        (region, case) → (max, median) of ``|F − F_paper| / max|F_paper|``.
    exact_force, paper_force : ndarray, shape (n_cases, n, n, 2)
        Exact and Eq 10 forces over the reservoir, per case of :data:`CASES`, N.
    z_core : ndarray, shape (m,)
        Distance from the coil face for the core-factor profile, m.
    core_factor : ndarray, shape (m,)
        B / B_air of the demagnetisation estimate along the axis.
    core_rows : list of CoreRow
    core : CoreModel
    core_factor_15 : float
        The estimate's B / B_air at 15 mm.
    equivalent_core_factor : float
        The scalar core factor that gives the estimate's ``|∂B̃²/∂x|`` at 15 mm.
    plant_gain : dict of str to float
        K = a·b/c of Eq 28 with the paper's ``b`` (``"paper"``) and Eq 8's (``"si"``),
        m/(s·A²).
    """

    params: Params
    particle: Particle
    maps: dict[str, PlaneMap]
    departure: dict[tuple[str, str], tuple[float, float]]
    exact_force: NDArray[np.float64]
    paper_force: NDArray[np.float64]
    z_core: NDArray[np.float64]
    core_factor: NDArray[np.float64]
    core_rows: list[CoreRow]
    core: CoreModel
    core_factor_15: float
    equivalent_core_factor: float
    plant_gain: dict[str, float]


def _grad_b2(cur: NDArray, ub: NDArray, uj: NDArray) -> tuple[NDArray, NDArray]:
    """Field and in-plane ∇(B²) of currents ``cur`` (4,) from per-coil unit fields and Jacobians."""
    b = np.tensordot(cur, ub, axes=(0, 0))
    return b, grad_b2_from(b, np.tensordot(cur, uj, axes=(0, 0)))[..., :2]


def run(params: Params | None = None) -> Result:
    """Compute the plane maps, the departure of Eq 10 from the exact force, and the core factor.

    Parameters
    ----------
    params : Params, optional
        Default ``Params()``.

    Returns
    -------
    Result

    Examples
    --------
    >>> res = run(Params(n=5, n_core=5))
    >>> sorted(res.maps)
    ['reservoir', 'roi']
    """
    p = Params() if params is None else params
    array, particle = p.array, p.particle
    reservoir_half, roi_half, n = p.reservoir_half, p.roi_half, p.n
    cases = {k: np.array(v) for k, v in CASES.items()}
    maps: dict[str, PlaneMap] = {}
    departure: dict[tuple[str, str], tuple[float, float]] = {}
    exact_all, paper_all = [], []
    coil = array.coil

    def profile(d: NDArray) -> NDArray:
        return axial_db2_dx(coil, np.ravel(d)).reshape(np.shape(d))

    for label, half in (("reservoir", reservoir_half), ("roi", roi_half)):
        grid, pts = plane_grid(half, n)
        ub, uj = array.unit_fields(pts)  # (4, n, n, 3), (4, n, n, 3, 3)
        b, g2 = _grad_b2(cases[MAP_CASE], ub, uj)
        speed = np.linalg.norm(particle.terminal_velocity(particle.force(g2)), axis=-1)
        maps[label] = PlaneMap(grid, b, g2, speed)
        xy = pts[..., :2]
        for name, cur in cases.items():
            f_ex = particle.force(_grad_b2(cur, ub, uj)[1])
            f_pp = paper_model_force(
                xy,
                np.broadcast_to(cur, (*xy.shape[:-1], 4)),
                profile,
                array.face_distance,
                particle,
            )
            # relative to the largest Eq 10 force over the region, not point by point, so
            # the points where the force nearly vanishes do not dominate the departure
            rel = np.linalg.norm(f_ex - f_pp, axis=-1) / np.linalg.norm(f_pp, axis=-1).max()
            departure[(label, name)] = (float(rel.max()), float(np.median(rel)))
            if label == "reservoir":
                exact_all.append(f_ex)
                paper_all.append(f_pp)

    core = CoreModel(coil=Coil())
    zc = np.linspace(0.0, p.core_z_max, p.n_core)
    factor = core.factor(zc)
    x15 = np.array([paper.B_DISTANCE])
    db2 = {
        "μr = 100 (paper)": float(axial_db2_dx(Coil(), x15)[0]),
        "demagnetisation estimate": float(core.axial_db2_dx(x15)[0]),
    }
    core_rows = []
    for name, g in db2.items():
        for amps in (1.0, 2.0):
            force = float(particle.force(g * amps**2))
            v = float(particle.terminal_velocity(force))
            core_rows.append(CoreRow(name, amps, g, force, v, float(particle.reynolds(v))))
    return Result(
        params=p,
        particle=particle,
        maps=maps,
        departure=departure,
        exact_force=np.array(exact_all),
        paper_force=np.array(paper_all),
        z_core=zc,
        core_factor=factor,
        core_rows=core_rows,
        core=core,
        core_factor_15=float(core.factor(x15)[0]),
        equivalent_core_factor=core.equivalent_core_factor(),
        plant_gain={k: particle.plant_gain(paper.b_constant(k)) for k in ("paper", "si")},
    )


def tables(res: Result) -> dict[str, dict[str, NDArray | list]]:
    """CSV columns: the plane maps (mm, mT, T²/m, mm/s), the departures, the core factor and table.

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict
        ``fig04b_maps_reservoir``, ``fig04b_maps_roi``, ``fig04b_model_departure``,
        ``fig04b_core_factor``, ``fig04b_core_table``.
    """
    out: dict[str, dict[str, NDArray | list]] = {}
    for label, m in res.maps.items():
        xx, yy = np.meshgrid(m.grid, m.grid, indexing="ij")
        out[f"fig04b_maps_{label}"] = {
            "x_mm": xx.ravel() * 1e3,
            "y_mm": yy.ravel() * 1e3,
            "B_mT": np.linalg.norm(m.b, axis=-1).ravel() * 1e3,
            "dB2_dx_T2_per_m": m.grad_b2[..., 0].ravel(),
            "dB2_dy_T2_per_m": m.grad_b2[..., 1].ravel(),
            "speed_mm_per_s": m.speed.ravel() * 1e3,
        }
    dep = res.departure
    out["fig04b_model_departure"] = {
        "region": [k[0] for k in dep],
        "case": [k[1] for k in dep],
        "max_rel_departure": [v[0] for v in dep.values()],
        "median_rel_departure": [v[1] for v in dep.values()],
    }
    out["fig04b_core_factor"] = {"z_mm": res.z_core * 1e3, "factor": res.core_factor}
    t = res.core_rows
    out["fig04b_core_table"] = {
        "core": [r.core for r in t],
        "current_A": [r.current for r in t],
        "dB2_dx_T2_per_m_per_A2": [r.db2_dx for r in t],
        "force_nN": [r.force * 1e9 for r in t],
        "speed_mm_per_s": [r.speed * 1e3 for r in t],
        "reynolds": [r.reynolds for r in t],
    }
    return out
