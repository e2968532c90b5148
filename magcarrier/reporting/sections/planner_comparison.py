"""Report section of the planner comparison: rows per planner, targets, which planner when.

Presents :class:`magcarrier.experiments.planner_comparison.Result`; the choice of
planner per criterion is made in the experiment (:func:`~magcarrier.experiments.
planner_comparison.recommend`), the sentences saying it here.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

from magcarrier.experiments.planner_comparison import (
    CONTROLLERS,
    Result,
    loop_stats,
    meeting_targets,
    recommend,
    stats,
)
from magcarrier.reporting.claims import judge
from magcarrier.reporting.report import Row

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["figures", "recommendation", "section"]

LABEL = "planners"
"""First column of the section's rows."""


def recommendation(result: Result) -> list[str]:
    """Sentences saying which planner to use when, from :func:`recommend` and the numbers."""
    st = stats(result)
    lp = loop_stats(result)
    rec = recommend(result)
    fast, short, safe = rec.fastest, rec.shortest, rec.clearest
    smooth, reliable = rec.smoothest, rec.most_reliable
    out = [
        f"Fastest: **{fast}** (median {st[fast]['time_med_ms']:.1f} ms per scene) — for "
        "replanning inside the control loop.",
        f"Shortest paths: **{short}** (median {st[short]['ratio_med']:.3f} × the shortest "
        "feasible path) — when time to goal matters more than margin.",
        f"Largest clearance: **{safe}** (median {st[safe]['clear_med_um']:.0f} µm beyond the "
        "particle radius) — for rigs with large tracking errors or uncertain walls.",
        f"Smoothest: **{smooth}** (median peak curvature {st[smooth]['kappa_med_per_mm']:.1f} "
        "1/mm).",
        f"Most reliable: **{reliable}** ({st[reliable]['success'] * 100:.1f} % of "
        f"{result.reached.shape[1]} scenes).",
    ]
    for c, best in rec.tracked.items():
        out.append(
            f"Tracked by {c}: **{best}**'s paths are followed best "
            f"({lp[best, c]['success'] * 100:.0f} % success, mean max deviation "
            f"{lp[best, c]['maxdev_um']:.1f} µm over {lp[best, c]['n']} scenes)."
        )
    return out


def section(result: Result) -> tuple[list[Row], str]:
    """Report rows per planner and the notes (targets, recommendation)."""
    st = stats(result)
    lp = loop_stats(result)
    n = result.reached.shape[1]
    rows: list[Row] = []
    for p, s in st.items():
        rows += [
            Row(
                LABEL,
                f"{p}: success on {n} scenes",
                "—",
                s["success"] * 100,
                "%",
                f"95 % CI {s['success_lo'] * 100:.1f}–{s['success_hi'] * 100:.1f} %; target >= 99 %",
            ),
            Row(
                LABEL,
                f"{p}: planning time, median",
                "—",
                s["time_med_ms"],
                "ms",
                f"p95 {s['time_p95_ms']:.1f} ms; CPU median {s['cpu_med_ms']:.1f} ms; paper scene "
                f"{s['paper_ms']:.1f} ms; target <= 50 ms"
                + (" (APF <= 5 ms)" if p == "apf" else ""),
            ),
            Row(
                LABEL,
                f"{p}: path length / shortest feasible, median",
                "—",
                s["ratio_med"],
                "",
                f"p95 {s['ratio_p95']:.3f}",
            ),
            Row(
                LABEL,
                f"{p}: min clearance beyond the particle radius, median",
                "—",
                s["clear_med_um"],
                "µm",
                f"smallest {s['clear_min_um']:.1f} µm",
            ),
            Row(
                LABEL,
                f"{p}: peak curvature, median over scenes",
                "—",
                s["kappa_med_per_mm"],
                "1/mm",
                f"median total turning {s['turn_med']:.2f} rad",
            ),
        ]
    for (p, c), s in lp.items():
        if s.get("n", 0):
            rows.append(
                Row(
                    LABEL,
                    f"{p} path tracked by {c}: success",
                    "—",
                    s["success"] * 100,
                    "%",
                    f"{s['n']} scenes, 95 % CI {s['success_lo'] * 100:.0f}–{s['success_hi'] * 100:.0f} %; "
                    f"max deviation {s['maxdev_um']:.1f} µm (95 % CI {s['maxdev_lo']:.1f}–{s['maxdev_hi']:.1f})",
                )
            )
    # the paper compares no planners: every row is a finding of ours, on the model
    rows = [dataclasses.replace(r, claim=judge(None, r.ours)) for r in rows]
    met = meeting_targets(result)
    notes = [
        f"{n} scenes: the paper scene and {n - 1} seeded random vessel scenes, every one "
        "solvable by construction. Times are wall-clock on this machine (2 cores shared "
        "with the rest of `make figures`); the CPU medians are the planner's own work.",
        "Planners meeting both targets (>= 99 % success, <= 50 ms median CPU time): "
        + (", ".join(met) if met else "none")
        + ".",
        "Which planner to use when (from the numbers above):",
        *[f"- {s}" for s in recommendation(result)],
    ]
    return rows, "\n".join(notes)


def figures(result: Result) -> dict[str, Figure]:
    """The paper scene with each planner's path; distributions; closed-loop outcome."""
    from magcarrier.plotting import planner_comparison as pl

    names = list(result.params.planners)
    lp = loop_stats(result)
    return {
        "planners_paths": pl.plot_planners_paths(
            result.scenes[0], {p: result.paths[p][0] for p in names}
        ),
        "planners_stats": pl.plot_planners_stats(
            names,
            {
                "planning time (ms)": result.time_s * 1e3,
                "length / shortest feasible": result.length / result.shortest[None, :],
                "min clearance beyond radius (µm)": result.clearance * 1e6,
                "peak curvature (1/mm)": result.curvature_peak * 1e-3,
            },
        ),
        "planners_closed_loop": pl.plot_planners_closed_loop(
            names,
            list(CONTROLLERS),
            {k: v for k, v in lp.items() if v.get("n", 0)},
        ),
    }
