"""Report section of Fig 6: the planned path's rows and notes, and Fig 6 A–C.

Presents :class:`magcarrier.experiments.planning.Result`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from magcarrier.experiments.planning import Result
from magcarrier.paper import PAPER_SPEEDS
from magcarrier.reporting.claims import Claim, judge
from magcarrier.reporting.report import Row

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["PAPER_STATUS", "condition_claim", "figures", "section"]

PAPER_STATUS = "reached"
"""What the paper's Fig 6C shows its APF path doing: it reaches the goal."""


def condition_claim(holds: bool, basis: str, evidence: str = "model") -> Claim:
    """The claim of a comparison that is a condition, not a tolerance: a bound the paper
    states (v ≤ 1 mm/s), an order it gives (B less than A), an outcome it shows (reached).

    Parameters
    ----------
    holds : bool
        Whether ours meets the paper's condition (computed by the caller).
    basis : str
        The condition and our value, one line.
    evidence : str
        One of :data:`magcarrier.reporting.claims.EVIDENCE`.

    Returns
    -------
    Claim
        ``"reproduced"`` when it holds, else ``"not reproduced"``: nothing is fitted.
    """
    return Claim("reproduced" if holds else "not reproduced", evidence, basis)


def _status_claim(status: str) -> Claim:
    """A planner's outcome against the paper's Fig 6C (the path reaches the goal)."""
    basis = f"the paper's path {PAPER_STATUS} the goal; ours: {status}"
    return condition_claim(status == PAPER_STATUS, basis)


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 6 and the reference trajectories.

    Parameters
    ----------
    res : Result

    Returns
    -------
    rows : list of Row
        Status, length (mm), clearance (µm), iterations, planning time (ms), the plain
        APF status and each trajectory's duration (s).
    notes : str
        Markdown notes with the APF parameters.
    """
    result, p, times, traj = res.result, res.apf, res.times, res.trajectories
    scene = res.scene
    t_med = float(np.median(times) * 1e3)
    rows = [
        Row("Fig 6C", "status", PAPER_STATUS, result.status, "",
            "Goal reached with the default parameters." if result.status == "reached" else f"The planner ended with {result.status!r}.",
            _status_claim(result.status)),
        Row("Fig 6C", "path length", None, result.length * 1e3, "mm", f"The paper gives no number; scene `{scene.name}`: {scene.description or 'no description'}",
            judge(None, result.length * 1e3)),
        Row("Fig 6C", "minimum clearance (surface to particle centre)", None, result.min_clearance * 1e6, "µm",
            f"Every segment checked; must be >= particle radius {scene.particle_radius * 1e6:.0f} µm: "
            + ("met." if result.min_clearance >= scene.particle_radius else "NOT met."), judge(None, result.min_clearance * 1e6)),
        Row("Fig 6C", "iterations (Eq 22 steps)", None, result.iterations, "", f"α = {p.alpha:g} m², steps clipped to {p.max_step * 1e6:.0f} µm and D/2.",
            judge(None, result.iterations)),
        Row("Fig 6C", "planning time (median)", None, t_med, "ms",
            f"The paper gives no time; our target is <= 5 ms (see make bench); {times.size} runs in the notebook kernel (fastest {times.min() * 1e3:.2f} ms).",
            judge(None, t_med)),
        Row("Fig 6C", "plain APF (no escapes) status", PAPER_STATUS, res.plain.status, "", "Same scene without the escape strategy.",
            _status_claim(res.plain.status)),
    ]  # fmt: skip
    for key, v in PAPER_SPEEDS.items():
        rows.append(Row("Fig 8/13", f"trajectory duration at {v * 1e6:g} µm/s ({key})", None, traj[key].duration, "s",
                        f"Sampling period of the reference giving that speed: {res.periods[key] * 1e3:.1f} ms per point."))  # fmt: skip
    n_edges, n_clots = len(scene.edges), len(scene.obstacles)
    notes = (
        f"The paper gives no coordinates for Fig 6; scene `{scene.name}` ({n_edges} edges, {n_clots} clots) is ours: "
        f"{scene.description or 'no description.'} Eq 15–22 are implemented as written with D(p) the exact distance from the "
        "particle centre to the nearest surface point **minus the particle radius** (obstacles inflated), U dimensionless, "
        f"ξ = {p.xi:g} 1/m², η = {p.eta:g} m², Q* = {p.q_star * 1e6:g} µm, α = {p.alpha:g} m², per-axis threshold "
        f"{p.threshold * 1e6:g} µm (the paper gives none of these values). Each step is clipped to {p.max_step * 1e6:g} µm and to "
        "half the current clearance, so the path is collision-free by construction (and checked segment-wise); the cap is halved when a step reverses the previous one (zig-zag damping). "
        "Panel A is clipped for display at ½η(3/Q*)². Stalls and oscillations are escaped by a seeded boundary walk "
        "(see `magcarrier.planning.apf`); the benchmark (`make bench`) reports the success rate over 200 random scenes."
    )
    return rows, notes


def figures(res: Result) -> dict[str, Figure]:
    """Fig 6 A–C.

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict of str to Figure
        ``{"fig06_planning": Figure}``.
    """
    from magcarrier.plotting.planning import plot_fig06_planning

    return {
        "fig06_planning": plot_fig06_planning(
            res.scene, res.result, res.potential, res.params.half_width
        )
    }
