"""Report section of the force maps (:mod:`magcarrier.experiments.force_maps`).

Rows, notes and figures: Eq 10 against the exact force, the core factor, K and T.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from magcarrier import paper
from magcarrier.experiments.force_maps import CASES, MAP_CASE, Result
from magcarrier.physics.coil import Coil
from magcarrier.reporting.claims import Claim, judge
from magcarrier.reporting.report import Row
from magcarrier.reporting.sections.curve_fit import B_RTOL, CORE_RTOL
from magcarrier.reporting.sections.planning import condition_claim

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["DEPARTURE_ATOL", "figures", "section"]

DEPARTURE_ATOL = 0.10
"""Agreement of the paper's force model (Eq 10) with the exact force, as a share of the
exact force's peak: a third of the ±30 % force mismatch the control studies' plant variants
impose (Fig 15's true-force rows), so a smaller departure does not change what they show."""


def _speed_claim(speed_mm_s: float) -> Claim:
    """Our terminal speed against the paper's bound "v will not exceed 1 mm/s" (§2.2)."""
    bound = paper.SPEED_BOUND * 1e3
    holds = speed_mm_s <= bound
    verdict = "holds" if holds else "does not hold"
    basis = f"ours/bound = {speed_mm_s / bound:.3g}: the paper's bound v ≤ {bound:g} mm/s {verdict}"
    return condition_claim(holds, basis)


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
                        f"median {med:.3g}; paper model: each coil's on-axis Eq 8 profile at the distance along its axis, no transverse force, no cross terms.",
                        judge(0.0, mx, atol=DEPARTURE_ATOL)))  # fmt: skip
    for r in res.core_rows:
        rows.append(Row("Eq 10", f"force at the centre, one coil at {r.current:g} A, {r.core}", "—", r.force * 1e9, "nN", f"|∂B̃²/∂x| = {r.db2_dx:.4g} T²/(m·A²) at 15 mm.",
                        judge(None, r.force * 1e9)))  # fmt: skip
        rows.append(Row("Eq 13", f"terminal speed, one coil at {r.current:g} A, {r.core}", paper.SPEED_BOUND * 1e3, r.speed * 1e3, "mm/s",
                        f'paper: "v will not exceed 1 mm/s"; Re = {r.reynolds:.3g} (paper: < 0.1).', _speed_claim(r.speed * 1e3)))  # fmt: skip
    # the paper's μr ("around 100") is the default coil's core factor
    mu_paper = Coil().core_factor
    k_paper, k_ours = res.plant_gain["paper"] * 1e3, res.plant_gain["si"] * 1e3
    rows += [
        Row("§2.1", "core factor B/B_air at 15 mm", mu_paper, res.core_factor_15, "", f"demagnetising factor N = {core.demagnetising_factor:.4f} (L/D = 4); "
            f"χ_app = {core.apparent_susceptibility:.3g}; force-equivalent scalar core factor at 15 mm {res.equivalent_core_factor:.3g}.",
            judge(mu_paper, res.core_factor_15, rtol=CORE_RTOL)),
        # K ∝ b, so the two differ by the two b and agree to the printed b's rounding
        Row("Eq 28", "K = a·b/c (b from Eq 8, μr = 100)", k_paper, k_ours, "mm/(s·A²)",
            "paper column: the printed b read as mT²/mm; K multiplies I², not I.", judge(k_paper, k_ours, rtol=B_RTOL)),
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
        f"`CoreModel().equivalent_core_factor()` = {res.equivalent_core_factor:.3g} is a scalar to use instead."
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
