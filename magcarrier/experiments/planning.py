"""Fig 6: APF path planning and the reference trajectories — computation, tables, report rows.

:func:`run` plans the scene (with and without the escape strategy), times the
planner and builds the reference trajectories at :data:`magcarrier.planning.trajectory.PAPER_SPEEDS`;
:func:`tables` gives the CSV columns and :func:`section` the report rows and notes
of the ``04_planning`` notebook.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from magcarrier.planning.apf import APFParams, PlannerWarning, PlanResult, plan
from magcarrier.planning.scene import Scene
from magcarrier.planning.trajectory import PAPER_SPEEDS, Trajectory
from magcarrier.reporting.report import Row
from magcarrier.validation import require_int, require_positive

__all__ = ["PlanningResult", "run", "section", "tables"]

PAPER_DURATION_RATIO = 4.0
"""Fig 8A/B: the 250 µm/s test lasts four times the 1 mm/s one."""


@dataclass(frozen=True)
class PlanningResult:
    """The planned path, its timing and the reference trajectories.

    Parameters
    ----------
    scene : Scene
    params : APFParams
    result : PlanResult
        The plan with the default escapes.
    times : ndarray, shape (repeats,)
        Wall time of repeated plans, s.
    plain : PlanResult
        The plan without escapes (``escape="none"``).
    trajectories : dict of str to Trajectory
        Smooth constant-speed references, one per :data:`PAPER_SPEEDS` key.
    periods : dict of str to float
        Sampling period giving each speed with one path point per period, s.
    by_period : dict of str to Trajectory
        The paper's way: one resampled point per sampling period.
    """

    scene: Scene
    params: APFParams
    result: PlanResult
    times: NDArray[np.float64]
    plain: PlanResult
    trajectories: dict[str, Trajectory]
    periods: dict[str, float]
    by_period: dict[str, Trajectory]


def run(scene: Scene, params: APFParams | None = None, *, repeats: int = 50) -> PlanningResult:
    """Plan ``scene``, time ``repeats`` plans, plan without escapes, build the trajectories.

    Parameters
    ----------
    scene : Scene
    params : APFParams, optional
        Default ``APFParams()``.
    repeats : int
        Number of timed plans (≥ 1).

    Returns
    -------
    PlanningResult

    Raises
    ------
    ParameterError
        When ``repeats`` < 1.
    """
    require_int("repeats", repeats, minimum=1)
    params = APFParams() if params is None else params
    result = plan(scene, params)
    times = np.array([plan(scene, params).wall_time_s for _ in range(repeats)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlannerWarning)
        plain = plan(scene, replace(params, escape="none"))
    ds = result.length / (result.path.shape[0] - 1)
    traj = {key: Trajectory.from_path(result.path, speed=v) for key, v in PAPER_SPEEDS.items()}
    periods = {key: ds / v for key, v in PAPER_SPEEDS.items()}  # sampling period giving that speed
    by_period = {
        key: Trajectory.from_path(result.path, sample_period=periods[key], smooth=False)
        for key in PAPER_SPEEDS
    }
    return PlanningResult(scene, params, result, times, plain, traj, periods, by_period)


def tables(
    res: PlanningResult, half_width: float = 1.5e-3, n_grid: int = 151, n_samples: int = 400
) -> dict[str, dict]:
    """CSV columns: the path, the repulsive potential grid, the trajectory table and the 1 mm/s reference.

    Parameters
    ----------
    res : PlanningResult
    half_width : float
        Half-width of the potential grid, m (> 0).
    n_grid : int
        Potential grid points per side (≥ 2).
    n_samples : int
        Samples of the 1 mm/s trajectory (≥ 2).

    Returns
    -------
    dict
        ``fig06c_path``, ``fig06a_repulsive_potential``, ``reference_trajectories``,
        ``trajectory_1mm_s`` (mm, µm/s, s, mm/s).

    Raises
    ------
    ParameterError
        When a parameter is out of range.
    """
    from magcarrier.plotting.planning import potential_grid

    require_positive("half_width", half_width)
    require_int("n_grid", n_grid, minimum=2)
    require_int("n_samples", n_samples, minimum=2)
    path = res.result.path
    gx, gy, gu = potential_grid(res.scene, res.params, half_width, n_grid)
    traj = res.trajectories
    t = np.linspace(0, traj["sim_fast"].duration, n_samples)
    pos, vel = traj["sim_fast"].at(t)
    return {
        "fig06c_path": {"x_mm": path[:, 0] * 1e3, "y_mm": path[:, 1] * 1e3},
        "fig06a_repulsive_potential": {
            "x_mm": gx.ravel() * 1e3,
            "y_mm": gy.ravel() * 1e3,
            "u_rep_clipped": gu.ravel(),
        },
        "reference_trajectories": {
            "case": list(PAPER_SPEEDS),
            "speed_um_s": [v * 1e6 for v in PAPER_SPEEDS.values()],
            "duration_s": [traj[k].duration for k in PAPER_SPEEDS],
            "sample_period_s": [res.periods[k] for k in PAPER_SPEEDS],
            "duration_by_period_s": [res.by_period[k].duration for k in PAPER_SPEEDS],
        },
        "trajectory_1mm_s": {
            "t_s": t,
            "x_mm": pos[:, 0] * 1e3,
            "y_mm": pos[:, 1] * 1e3,
            "vx_mm_s": vel[:, 0] * 1e3,
            "vy_mm_s": vel[:, 1] * 1e3,
        },
    }


def section(res: PlanningResult) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 6 and the reference trajectories.

    Parameters
    ----------
    res : PlanningResult

    Returns
    -------
    rows : list of Row
        Status, length (mm), clearance (µm), iterations, planning time (ms), the plain
        APF status, the 250 µm/s vs 1 mm/s duration ratio (paper: 4) and each
        trajectory's duration (s).
    notes : str
        Markdown notes with the APF parameters.
    """
    result, p, times, traj = res.result, res.params, res.times, res.trajectories
    ratio = traj["sim_slow"].duration / traj["sim_fast"].duration
    rows = [
        Row("Fig 6C", "status", "reached", result.status, "", "Goal reached with the default parameters (no escape needed on this scene)."),
        Row("Fig 6C", "path length", None, result.length * 1e3, "mm", "The paper gives no number; our scene coordinates are a reconstruction."),
        Row("Fig 6C", "minimum clearance (surface to particle centre)", None, result.min_clearance * 1e6, "µm",
            f"Every segment checked; must be >= particle radius {res.scene.particle_radius * 1e6:.0f} µm."),
        Row("Fig 6C", "iterations (Eq 22 steps)", None, result.iterations, "", f"α = {p.alpha:g} m², steps clipped to {p.max_step * 1e6:.0f} µm and D/2."),
        Row("Fig 6C", "planning time (median)", None, float(np.median(times) * 1e3), "ms",
            f"The paper gives no time; our target is <= 5 ms (see make bench); {times.size} runs in the notebook kernel on a shared 2-core machine (fastest {times.min() * 1e3:.2f} ms)."),
        Row("Fig 6C", "plain APF (no escapes) status", "reached", res.plain.status, "", "Same scene without the escape strategy."),
        Row("Fig 8A/B", "duration ratio 250 µm/s vs 1 mm/s", PAPER_DURATION_RATIO, ratio, "", "Paper: the second test is four times longer than the first."),
    ]  # fmt: skip
    for key, v in PAPER_SPEEDS.items():
        rows.append(Row("Fig 8/13", f"trajectory duration at {v * 1e6:g} µm/s ({key})", None, traj[key].duration, "s",
                        f"Sampling period of the reference giving that speed: {res.periods[key] * 1e3:.1f} ms per point."))  # fmt: skip
    notes = (
        "The paper gives no coordinates for Fig 6; `data/scenes/paper.toml` places a 0.8 mm channel with two bends "
        "diagonally across the 3 x 3 mm ROI, two clots attached to alternate walls and one free clot, matching the "
        "figure's layout. Eq 15–22 are implemented as written with D(p) the exact distance from the particle centre "
        "to the nearest surface point **minus the particle radius** (obstacles inflated), U dimensionless, "
        f"ξ = {p.xi:g} 1/m², η = {p.eta:g} m², Q* = {p.q_star * 1e6:g} µm, α = {p.alpha:g} m², per-axis threshold "
        f"{p.threshold * 1e6:g} µm (the paper gives none of these values). Each step is clipped to {p.max_step * 1e6:g} µm and to "
        "half the current clearance, so the path is collision-free by construction (and checked segment-wise); the cap is halved when a step reverses the previous one (zig-zag damping). "
        "Panel A is clipped for display at ½η(3/Q*)². Stalls and oscillations are escaped by a seeded boundary walk "
        "(see `magcarrier.planning.apf`); the benchmark (`make bench`) reports the success rate over 200 random scenes."
    )
    return rows, notes
