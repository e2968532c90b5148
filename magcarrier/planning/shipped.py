"""The shipped scenes, planned: :func:`planned` gives a scene of ``data/scenes/`` and its
APF path, cached because every control experiment plans the same few scenes."""

from __future__ import annotations

import functools
import warnings

import numpy as np

from magcarrier.planning.apf import plan
from magcarrier.planning.scene import Scene, scene_path

__all__ = ["planned"]


@functools.lru_cache(maxsize=8)
def planned(scene_name: str) -> tuple[Scene, np.ndarray]:
    """``(scene, APF path (n, 2) m)`` of a shipped scene (cached).

    Parameters
    ----------
    scene_name : str
        Name of a scene file of ``data/scenes/`` (without ``.toml``).

    Raises
    ------
    RuntimeError
        When the planner does not reach the scene's goal.
    """
    scene = Scene.load(scene_path(scene_name))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = plan(scene)
    if result.status != "reached":
        raise RuntimeError(f"planner did not reach the goal of {scene_name!r}: {result.status}")
    return scene, result.path
