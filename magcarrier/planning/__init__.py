"""Planning: scenes, the artificial potential field planner (Eq 15-22) and trajectories.

A :class:`Scene` (reservoir, obstacles, start, goal; TOML files found by
:func:`find_scene`) goes into :func:`plan`, whose :class:`PlanResult` path becomes a
timed reference with :meth:`Trajectory.from_path`.
"""

from magcarrier.planning.apf import APFParams, PlannerWarning, PlanResult, plan
from magcarrier.planning.scene import Obstacle, Scene, find_scene, random_scene, scene_path
from magcarrier.planning.trajectory import PAPER_SPEEDS, Trajectory

__all__ = [
    "PAPER_SPEEDS",
    "APFParams",
    "Obstacle",
    "PlanResult",
    "PlannerWarning",
    "Scene",
    "Trajectory",
    "find_scene",
    "plan",
    "random_scene",
    "scene_path",
]
