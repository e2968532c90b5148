"""Four-coil field, ∇B² and speed maps; the paper's force model (Eq 10) vs the exact one; the core factor.

:func:`run` computes everything the ``03_force_maps`` notebook shows (from
:mod:`magcarrier.physics.coil_array`, :mod:`magcarrier.physics.actuation` and
:mod:`magcarrier.physics.iron_core`); :func:`section`, :func:`tables` and
:func:`figures` give the report rows and notes, the CSV columns and the figures.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from magcarrier import paper
from magcarrier.physics.actuation import paper_model_force
from magcarrier.physics.coil import Coil
from magcarrier.physics.coil_array import CoilArray, plane_grid
from magcarrier.physics.eq9_fit import axial_db2_dx
from magcarrier.physics.iron_core import CoreModel
from magcarrier.physics.loops import grad_b2_from
from magcarrier.physics.particle import Particle
from magcarrier.reporting.report import Row
from magcarrier.validation import require, require_int, require_positive

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = [
    "CASES",
    "MAP_CASE",
    "CoreRow",
    "Params",
    "PlaneMap",
    "Result",
    "figures",
    "run",
    "section",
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
        |∂B̃²/∂x| at 15 mm per A², T²/(m·A²).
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
        require_positive("reservoir_half", self.reservoir_half)
        require_positive("roi_half", self.roi_half)
        require(
            self.roi_half <= self.reservoir_half,
            "roi_half",
            self.roi_half,
            f"<= reservoir_half ({self.reservoir_half:g})",
        )
        require_int("n", self.n, minimum=2)
        require_int("n_core", self.n_core, minimum=2)
        require_positive("core_z_max", self.core_z_max)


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
        (region, case) → (max, median) of |F − F_paper| / max|F_paper|.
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


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of the force-map section.

    Parameters
    ----------
    res : Result

    Returns
    -------
    rows : list of Row
        Eq 10 departures, force (nN) and terminal speed (mm/s, against the paper's
        1 mm/s bound) per core model, the core factor at 15 mm, K (mm/(s·A²)) and T (ms).
    notes : str
        Markdown notes.
    """
    particle, core = res.particle, res.core
    rows = []
    for (label, name), (mx, med) in res.departure.items():
        rows.append(Row("Eq 10", f"max |F − F_paper| / max|F_paper|, {name}, {label}", 0.0, mx, "",
                        f"median {med:.3g}; paper model: each coil's on-axis Eq 8 profile at the distance along its axis, no transverse force, no cross terms."))  # fmt: skip
    for r in res.core_rows:
        rows.append(Row("Eq 10", f"force at the centre, one coil at {r.current:g} A, {r.core}", "—", r.force * 1e9, "nN", f"|∂B̃²/∂x| = {r.db2_dx:.4g} T²/(m·A²) at 15 mm."))  # fmt: skip
        rows.append(Row("Eq 13", f"terminal speed, one coil at {r.current:g} A, {r.core}", paper.SPEED_BOUND * 1e3, r.speed * 1e3, "mm/s",
                        f'paper: "v will not exceed 1 mm/s"; Re = {r.reynolds:.3g} (paper: < 0.1).'))  # fmt: skip
    rows += [
        Row("§2.1", "core factor B/B_air at 15 mm", 100.0, res.core_factor_15, "", f"demagnetising factor N = {core.demagnetising_factor:.4f} (L/D = 4); "
            f"χ_app = {core.apparent_susceptibility:.3g}; force-equivalent scalar core factor at 15 mm {core.equivalent_core_factor():.3g}."),
        Row("Eq 28", "K = a·b/c (b from Eq 8, μr = 100)", particle.plant_gain(paper.b_constant("paper")) * 1e3, particle.plant_gain(paper.b_constant("si")) * 1e3, "mm/(s·A²)",
            "paper column: the printed b read as mT²/mm; K multiplies I², not I."),
        Row("Eq 28", "T = m/c", "—", particle.time_constant * 1e3, "ms", f"particle density {particle.density:g} kg/m³ (PLA/iron oxide, our choice)."),
    ]  # fmt: skip
    return rows, _notes(res)


def _notes(res: Result) -> str:
    """Markdown notes, every number from ``res``."""
    core, arr = res.core, res.params.array
    rod = core.coil
    mu = next(r for r in res.core_rows if r.core.startswith("μr") and r.current == 1.0)
    est = next(r for r in res.core_rows if not r.core.startswith("μr") and r.current == 1.0)
    side_roi = 2 * res.params.roi_half * 1e3
    side_res = 2 * res.params.reservoir_half * 1e3
    return (
        f'The "+x coil" sits on +x, {arr.face_distance * 1e3:g} mm from the centre, and pulls toward +x; a positive '
        'current makes each coil\'s field at its face point into the reservoir ("same direction in all coils"), so '
        "opposite coils' fields oppose at the centre. The paper's model (Eq 10) takes one coil at a time on its axis; "
        "off the axis the true force has a transverse component, and with two coils on, the cross term "
        "2 I_1 I_2 ∇(B_1·B_2) is large: the table rows give how far the paper's model departs over the ROI "
        f"({side_roi:g}×{side_roi:g} mm) and the reservoir ({side_res:g}×{side_res:g} mm).\n\n"
        f"**Core.** The paper multiplies the air-core field by μr = {rod.core_factor:g}. A steel rod "
        f"({rod.core_length * 1e3:g} mm × {2 * rod.inner_radius * 1e3:g} mm, L/D = {rod.core_length / (2 * rod.inner_radius):g}) "
        f"has a magnetometric demagnetising factor N = {core.demagnetising_factor:.3f} (computed exactly from Maxwell's "
        f"mutual inductance), so its apparent susceptibility is (μr−1)/(1+N(μr−1)) = {core.apparent_susceptibility:.3g} "
        f"(≈ 1/N = {1 / core.demagnetising_factor:.3g} whatever μr); modelled as a uniformly magnetised rod (a "
        "surface-current solenoid, the loops of `magcarrier.physics.loops`, front flush with the face) it raises B by "
        f"{res.core_factor_15:.2g}× at {paper.B_DISTANCE * 1e3:g} mm, and the force by {mu.db2_dx / est.db2_dx:.0f}× less "
        f"than μr = {rod.core_factor:g} does. With μr = {rod.core_factor:g} a {2 * res.particle.radius * 1e6:.0f} µm particle "
        f"would reach {mu.speed:.2g} m/s at 1 A (Re = {mu.reynolds:.3g}, Stokes drag invalid), against the paper's "
        f'"< {paper.SPEED_BOUND * 1e3:g} mm/s"; the estimate gives {est.speed * 1e3:.2g} mm/s (Re = {est.reynolds:.2g}). '
        f"The paper's value stays the default for reproduction (`Coil(core_factor={rod.core_factor:g})`); "
        f"`CoreModel().equivalent_core_factor()` = {core.equivalent_core_factor():.3g} is a scalar to use instead."
    )


def figures(res: Result) -> dict[str, Figure]:
    """The plane maps (reservoir and ROI), the departure of Eq 10 and the core factor.

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict of str to Figure
        ``fig04b_maps_reservoir``, ``fig04b_maps_roi``, ``fig04b_model_departure``,
        ``fig04b_core_factor``.
    """
    from magcarrier.plotting.force_maps import (
        plot_fig04b_core_factor,
        plot_fig04b_maps,
        plot_fig04b_model_departure,
    )

    mu = res.params.array.coil.core_factor
    out = {}
    for label, m in res.maps.items():
        roi = 2 * res.params.roi_half if label == "reservoir" else None
        title = f"{MAP_CASE.replace(' at ', ' coils at ')}, {label} (μr = {mu:g})"
        out[f"fig04b_maps_{label}"] = plot_fig04b_maps(
            m.grid, m.b, m.grad_b2, m.speed, title, roi=roi
        )
    out["fig04b_model_departure"] = plot_fig04b_model_departure(
        res.maps["reservoir"].grid, res.exact_force, res.paper_force, list(CASES)
    )
    out["fig04b_core_factor"] = plot_fig04b_core_factor(res.z_core, res.core_factor, mu)
    return out
