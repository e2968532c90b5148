"""Helpers shared by the control experiments (Fig 8, Fig 15 and the studies built on them).

* :func:`planned` — a shipped scene and its APF path (cached: every experiment plans the
  same scenes);
* :func:`gain_set` — the loop-unit gains of ``data/gains/anpid_<name>.json``, whole or
  their linear (PID) part.
"""

from __future__ import annotations

import functools
import warnings
from typing import Any

import numpy as np

from magcarrier.control.tuning import GAINS_DIR, load_gains

__all__ = ["LINEAR_GAINS", "gain_set", "planned"]

LINEAR_GAINS = ("tf", "kp", "ki", "kd")
"""The parameters of an A-NPID gain set that a PID keeps ("only the PID gains left", §3.2)."""


@functools.lru_cache(maxsize=8)
def planned(scene_name: str) -> tuple[Any, np.ndarray]:
    """``(scene, APF path (n, 2) m)`` of a shipped scene (cached).

    Raises
    ------
    RuntimeError
        When the planner does not reach the scene's goal.
    """
    from magcarrier.planning.apf import plan
    from magcarrier.planning.scene import Scene, scene_path

    scene = Scene.load(scene_path(scene_name))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = plan(scene)
    if result.status != "reached":
        raise RuntimeError(f"planner did not reach the goal of {scene_name!r}: {result.status}")
    return scene, result.path


def gain_set(name: str, kind: str = "anpid") -> dict[str, Any]:
    """Loop-unit gains of ``data/gains/anpid_<name>.json``.

    Parameters
    ----------
    name : str
        Gain set (``"hand"``, ``"hand_normalized"``, ``"tuned"`` …).
    kind : {"anpid", "pid"}
        ``"pid"``: only :data:`LINEAR_GAINS`.

    Returns
    -------
    dict
        Parameter name → value (loop units).
    """
    _, gains = load_gains(GAINS_DIR / f"anpid_{name}.json")
    if kind == "pid":
        return {k: v for k, v in gains.items() if k in LINEAR_GAINS}
    return gains
