"""One entry point for the three planners: ``plan(scene, planner="apf"|"fmm"|"grid")``.

* ``"apf"`` — the paper's artificial potential field (:mod:`magcarrier.planning.apf`);
* ``"fmm"`` — fast marching on the distance field (:mod:`magcarrier.planning.fmm`);
* ``"grid"`` — Dijkstra with clearance on an occupancy grid
  (:mod:`magcarrier.planning.grid_search`).

All return a :class:`~magcarrier.planning.apf.PlanResult`; only ``status == "reached"``
means a collision-free path to the goal.
"""

from __future__ import annotations

import warnings
from typing import Any

from magcarrier.planning.apf import PlannerWarning, PlanResult
from magcarrier.planning.scene import Scene
from magcarrier.validation import ParameterError

__all__ = ["PLANNERS", "plan"]

PLANNERS = ("apf", "fmm", "grid")
"""Planner names accepted by :func:`plan` (and ``magcarrier plan --planner``)."""


def plan(
    scene: Scene, planner: str = "apf", params: Any = None, *, quiet: bool = False
) -> PlanResult:
    """Plan ``scene`` with the named planner.

    Parameters
    ----------
    scene : Scene
    planner : {"apf", "fmm", "grid"}
    params : APFParams, FMMParams or GridParams, optional
        The planner's parameters (default: its defaults).
    quiet : bool
        Silence the warnings (the APF's narrow-passage ones stay in ``PlanResult.warnings``).

    Warns
    -----
    PlannerWarning
        When the scene has more than two edges: only two edges make a channel (the polygon
        closed across their ends, which a path may not leave through); with more, every
        edge is a wall to keep clear of, but a path may pass round them outside the vessel
        they draw (a vessel blocked by a third edge is not reported as blocked).

    Raises
    ------
    ParameterError
        On an unknown planner name.
    """
    if planner == "apf":
        from magcarrier.planning.apf import plan as run
    elif planner == "fmm":
        from magcarrier.planning.fmm import plan as run
    elif planner == "grid":
        from magcarrier.planning.grid_search import plan as run
    else:
        raise ParameterError("planner", planner, f"one of {list(PLANNERS)}")
    if len(scene.edges) > 2 and not quiet:
        warnings.warn(
            f"scene {scene.name!r} has {len(scene.edges)} edges: only two edges make a channel, "
            "so the path is kept clear of every edge but may pass round them, outside the "
            "vessel they draw",
            PlannerWarning,
            stacklevel=2,
        )
    if quiet:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return run(scene, params)
    return run(scene, params)
