"""Fig 6: APF path planning and the reference trajectories.

:func:`run` plans the scene (with and without the escape strategy), times the
planner, builds the reference trajectories at :data:`magcarrier.paper.PAPER_SPEEDS`
and the repulsive potential on a grid; :func:`section`, :func:`tables` and
:func:`figures` give the report rows and notes, the CSV columns and Fig 6 of the
``04_planning`` notebook.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from magcarrier.paper import PAPER_SPEEDS, ROI_SIZE
from magcarrier.planning.apf import APFParams, PlannerWarning, PlanResult, plan, repulsive_potential
from magcarrier.planning.scene import Scene, find_scene
from magcarrier.planning.trajectory import Trajectory
from magcarrier.reporting.report import Row
from magcarrier.validation import require, require_int, require_positive

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["Params", "Result", "figures", "potential_grid", "run", "section", "tables"]


def potential_grid(
    scene: Scene,
    params: APFParams,
    half_width: float = ROI_SIZE / 2,
    n: int = 121,
    cap: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Repulsive potential (Eq 18 summed as in Eq 21) on a square grid around the origin.

    Parameters
    ----------
    scene : Scene
    params : APFParams
    half_width : float
        Half side of the square, m (default: half the paper's ROI).
    n : int
        Grid points per side.
    cap : float, optional
        Upper clip of the potential (dimensionless) for display; default: the
        potential at D = Q*/4 of a single item, ``½ η (3/Q*)²``.

    Returns
    -------
    x, y : ndarray, shape (n, n)
        Grid coordinates, m.
    u : ndarray, shape (n, n)
        Clipped repulsive potential (dimensionless).

    Examples
    --------
    >>> from magcarrier.planning.scene import Scene, scene_path
    >>> x, y, u = potential_grid(Scene.load(scene_path("paper")), APFParams(), n=5)
    >>> u.shape
    (5, 5)
    """
    g = np.linspace(-half_width, half_width, n)
    x, y = np.meshgrid(g, g)
    u = repulsive_potential(scene, np.stack([x, y], axis=-1), params)
    if cap is None:
        cap = 0.5 * params.eta * (3.0 / params.q_star) ** 2
    return x, y, np.minimum(u, cap)


@dataclass(frozen=True)
class Params:
    """Inputs of the Fig 6 computation.

    Parameters
    ----------
    scene : str or Path
        A scene name (``"paper"``) or a scene TOML file (:func:`~magcarrier.planning.scene.find_scene`).
    apf : APFParams
        Planner parameters.
    repeats : int
        Number of timed plans (≥ 1).
    half_width : float
        Half side of the plotted square and potential grid, m (> 0).
    n_grid : int
        Potential grid points per side (≥ 2).
    n_samples : int
        Samples of the tabulated 1 mm/s trajectory (≥ 2).

    Raises
    ------
    ParameterError
        When a parameter is out of range.
    """

    scene: str | Path = "paper"
    apf: APFParams = field(default_factory=APFParams)
    repeats: int = 50
    half_width: float = ROI_SIZE / 2
    n_grid: int = 151
    n_samples: int = 400

    def __post_init__(self) -> None:
        require(isinstance(self.scene, str | Path), "scene", self.scene, "a scene name or a path")
        require_int("repeats", self.repeats, minimum=1)
        require_positive("half_width", self.half_width)
        require_int("n_grid", self.n_grid, minimum=2)
        require_int("n_samples", self.n_samples, minimum=2)


@dataclass(frozen=True)
class Result:
    """The planned path, its timing and the reference trajectories.

    Parameters
    ----------
    params : Params
    scene : Scene
    apf : APFParams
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
    potential : tuple of 3 ndarray, each shape (n_grid, n_grid)
        ``(x, y, u)`` of :func:`potential_grid`, m and dimensionless.
    """

    params: Params
    scene: Scene
    apf: APFParams
    result: PlanResult
    times: NDArray[np.float64]
    plain: PlanResult
    trajectories: dict[str, Trajectory]
    periods: dict[str, float]
    by_period: dict[str, Trajectory]
    potential: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


def run(params: Params | None = None) -> Result:
    """Plan the scene, time repeated plans, plan without escapes, build the trajectories.

    Parameters
    ----------
    params : Params, optional
        Default ``Params()`` (the paper scene).

    Returns
    -------
    Result

    Examples
    --------
    >>> res = run(Params(repeats=1, n_grid=5))
    >>> res.result.status
    'reached'
    """
    p = Params() if params is None else params
    scene = Scene.load(find_scene(p.scene))
    apf = p.apf
    result = plan(scene, apf)
    times = np.array([plan(scene, apf).wall_time_s for _ in range(p.repeats)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlannerWarning)
        plain = plan(scene, replace(apf, escape="none"))
    ds = result.length / (result.path.shape[0] - 1)
    traj = {key: Trajectory.from_path(result.path, speed=v) for key, v in PAPER_SPEEDS.items()}
    periods = {key: ds / v for key, v in PAPER_SPEEDS.items()}  # sampling period giving that speed
    by_period = {
        key: Trajectory.from_path(result.path, sample_period=periods[key], smooth=False)
        for key in PAPER_SPEEDS
    }
    x, y, u = potential_grid(scene, apf, p.half_width, p.n_grid)
    u = np.where(scene.inside_channel(np.stack([x, y], axis=-1)), u, np.nan)
    return Result(p, scene, apf, result, times, plain, traj, periods, by_period, (x, y, u))


def tables(res: Result) -> dict[str, dict]:
    """CSV columns: the path, the repulsive potential grid, the trajectory table and the 1 mm/s reference.

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict
        ``fig06c_path``, ``fig06a_repulsive_potential``, ``reference_trajectories``,
        ``trajectory_1mm_s`` (mm, µm/s, s, mm/s).
    """
    path = res.result.path
    gx, gy, gu = res.potential
    traj = res.trajectories
    t = np.linspace(0, traj["sim_fast"].duration, res.params.n_samples)
    pos, vel = traj["sim_fast"].at(t)
    return {
        "fig06c_path": {"x_mm": path[:, 0] * 1e3, "y_mm": path[:, 1] * 1e3},
        "fig06a_repulsive_potential": {
            "x_mm": gx.ravel() * 1e3,
            "y_mm": gy.ravel() * 1e3,
            "u_rep_clipped": gu.ravel(),  # NaN outside the channel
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
    rows = [
        Row("Fig 6C", "status", "reached", result.status, "",
            "Goal reached with the default parameters." if result.status == "reached" else f"The planner ended with {result.status!r}."),
        Row("Fig 6C", "path length", None, result.length * 1e3, "mm", f"The paper gives no number; scene `{scene.name}`: {scene.description or 'no description'}"),
        Row("Fig 6C", "minimum clearance (surface to particle centre)", None, result.min_clearance * 1e6, "µm",
            f"Every segment checked; must be >= particle radius {scene.particle_radius * 1e6:.0f} µm: "
            + ("met." if result.min_clearance >= scene.particle_radius else "NOT met.")),
        Row("Fig 6C", "iterations (Eq 22 steps)", None, result.iterations, "", f"α = {p.alpha:g} m², steps clipped to {p.max_step * 1e6:.0f} µm and D/2."),
        Row("Fig 6C", "planning time (median)", None, float(np.median(times) * 1e3), "ms",
            f"The paper gives no time; our target is <= 5 ms (see make bench); {times.size} runs in the notebook kernel (fastest {times.min() * 1e3:.2f} ms)."),
        Row("Fig 6C", "plain APF (no escapes) status", "reached", res.plain.status, "", "Same scene without the escape strategy."),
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
