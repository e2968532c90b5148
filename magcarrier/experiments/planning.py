"""Fig 6: APF path planning and the reference trajectories.

:func:`run` plans the scene (with and without the escape strategy), times the
planner, builds the reference trajectories at :data:`magcarrier.paper.PAPER_SPEEDS`
and the repulsive potential on a grid
(:func:`magcarrier.planning.potential_map.potential_grid`); :func:`tables` gives the CSV
columns of the ``04_planning`` notebook, :mod:`magcarrier.reporting.sections.planning` its
report rows, notes and Fig 6.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from magcarrier.paper import PAPER_SPEEDS, ROI_SIZE
from magcarrier.planning.apf import APFParams, PlannerWarning, PlanResult, plan
from magcarrier.planning.potential_map import potential_grid
from magcarrier.planning.scene import Scene, find_scene
from magcarrier.planning.trajectory import Trajectory
from magcarrier.validation import require, require_int, require_positive

__all__ = ["Params", "Result", "run", "tables"]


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
        ``(x, y, u)`` of :func:`~magcarrier.planning.potential_map.potential_grid`, m and
        dimensionless.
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
