"""Planner comparison: APF vs fast marching vs grid search, open and closed loop.

:func:`run` plans ``n_scenes`` seeded random vessel scenes
(:func:`magcarrier.planning.scene.random_scene`, all solvable by construction) plus the
paper scene with every planner and measures, per scene and planner: success (status
``"reached"``, the path checked collision-free), path length against the shortest
feasible path (grid search with zero clearance weight and zero margin, within ~3 % of
the true shortest path: ``tests/test_planners_grid_fmm.py``), minimum clearance beyond
the particle radius, curvature (:func:`magcarrier.planning.curvature.path_curvature`: total
turning angle, and the peak ``|Δθ|/Δs`` on the path resampled every 20 µm, a polyline's
corner counting as its angle over 20 µm), and planning time (wall clock and thread CPU
time of one plan, this machine). Then the closed
loop: the paths of the first ``closed_loop_scenes`` scenes (the paper scene first) are
timed at ``speed`` and tracked by A-NPID (tuned gains) and by the MPC on the paper plant
with the wall meniscus and 1 µm measurement noise (one seed per scene); success = goal
reached without touching a clot or wall.

:func:`stats` and :func:`loop_stats` summarise them per planner, :func:`meeting_targets`
and :func:`recommend` decide from them which planner meets the targets and which to use
when; :mod:`magcarrier.reporting.sections.planner_comparison` says so in the report.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.planning.curvature import path_curvature
from magcarrier.planning.planners import PLANNERS, plan
from magcarrier.planning.scene import Scene, random_scene, scene_path
from magcarrier.validation import require, require_int, require_positive

__all__ = [
    "CONTROLLERS",
    "CPU_TARGET_MS",
    "SUCCESS_TARGET",
    "Params",
    "Recommendation",
    "Result",
    "loop_stats",
    "meeting_targets",
    "recommend",
    "run",
    "stats",
    "tables",
]

CONTROLLERS = ("anpid", "mpc")
"""Controllers of the closed-loop part."""


@dataclass(frozen=True)
class Params:
    """Inputs of the planner comparison.

    Parameters
    ----------
    n_scenes : int
        Random scenes (seeds ``0 .. n_scenes-1``), >= 1; the report's success rates use 200.
    quick : bool
        Test mode: 1 random scene; the paper scene alone in closed loop, at 1 mm/s with
        1.5 s settling.
    closed_loop_scenes : int
        Scenes (paper scene first, then the random ones) whose paths are tracked, >= 1.
    speed : float
        Average speed of the tracked references, m/s (> 0).
    planners : tuple of str
        Planner names (:data:`magcarrier.planning.planners.PLANNERS`).
    """

    n_scenes: int = 200
    quick: bool = False
    closed_loop_scenes: int = 20
    speed: float = 500e-6
    planners: tuple[str, ...] = PLANNERS

    def __post_init__(self) -> None:
        require_int("n_scenes", self.n_scenes, minimum=1, maximum=100_000)
        require_int("closed_loop_scenes", self.closed_loop_scenes, minimum=1, maximum=10_000)
        require_positive("speed", self.speed)
        require(
            len(self.planners) >= 1 and all(p in PLANNERS for p in self.planners),
            "planners",
            self.planners,
            f"a non-empty tuple of {list(PLANNERS)}",
        )

    @property
    def scenes_used(self) -> int:
        """Random scenes planned (1 in quick mode)."""
        return 1 if self.quick else self.n_scenes

    @property
    def loop_used(self) -> int:
        """Scenes tracked in closed loop (1, the paper scene, in quick mode)."""
        return 1 if self.quick else self.closed_loop_scenes


@dataclass(frozen=True, eq=False)
class Result:
    """Per-scene, per-planner measurements (arrays of shape (n_planners, n_total)).

    ``scenes[0]`` is the paper scene; ``paths[p][k]`` the path of planner ``p`` on scene
    ``k``; lengths, clearances in m, time in s, turning in rad, curvature in 1/m.
    ``loop`` maps ``(planner, controller)`` to per-scene dicts of closed-loop metrics.
    """

    params: Params
    scenes: list[Scene]
    paths: dict[str, list[NDArray[np.float64]]]
    reached: NDArray[np.bool_]
    length: NDArray[np.float64]
    shortest: NDArray[np.float64]
    clearance: NDArray[np.float64]
    time_s: NDArray[np.float64]
    cpu_s: NDArray[np.float64]
    turning: NDArray[np.float64]
    curvature_peak: NDArray[np.float64]
    loop: dict[tuple[str, str], dict[str, NDArray]]


def _closed_loop(
    scenes: list[Scene],
    paths: list[NDArray[np.float64]],
    controller: str,
    speed: float,
    settle: float = 3.0,
) -> dict[str, NDArray]:
    from magcarrier.control.disturbances import Disturbances, Meniscus
    from magcarrier.control.gains import controller_from_gains
    from magcarrier.control.mpc import MPC
    from magcarrier.control.simulator import System, simulate
    from magcarrier.experiments._common import gain_set
    from magcarrier.planning.trajectory import Trajectory

    system = System.build("paper")
    if controller == "mpc":
        ctrl: Any = MPC.for_system(system, time_limit=math.inf)
    else:
        ctrl = controller_from_gains(controller, gain_set("tuned", controller), system)
    trajs = [Trajectory.from_path(p, speed=speed) for p in paths]
    dist = Disturbances(meniscus=Meniscus(), noise_std=1e-6)
    res = simulate(
        trajs, ctrl, system, disturbances=dist, seed=list(range(len(trajs))), settle_time=settle
    )
    out: dict[str, list] = {"reached": [], "collided": [], "max_dev_m": [], "ise_m2s": []}
    for j, sc in enumerate(scenes):
        m = res.run(j).metrics(sc)
        out["reached"].append(bool(m.reached[0]))
        out["collided"].append(bool(m.collided[0]))
        out["max_dev_m"].append(float(m.max_dev[0]))
        out["ise_m2s"].append(float(np.sum(m.ise)))
    return {k: np.asarray(v) for k, v in out.items()}


def run(params: Params) -> Result:
    """Plan every scene with every planner, then track the first scenes' paths."""
    from magcarrier.planning.grid_search import GridParams

    scenes = [Scene.load(scene_path("paper"))] + [
        random_scene(s) for s in range(params.scenes_used)
    ]
    names = params.planners
    shape = (len(names), len(scenes))
    reached = np.zeros(shape, bool)
    length, clear, tsec, tcpu, turn, kap = (np.full(shape, np.nan) for _ in range(6))
    paths: dict[str, list] = {p: [] for p in names}
    shortest = np.full(len(scenes), np.nan)
    ref = GridParams(clearance_weight=0.0, margin=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k, sc in enumerate(scenes):
            s = plan(sc, "grid", ref)
            shortest[k] = s.length if s.reached else np.nan
            for i, name in enumerate(names):
                t0, c0 = time.perf_counter(), time.thread_time()
                r = plan(sc, name)
                tsec[i, k] = time.perf_counter() - t0
                tcpu[i, k] = time.thread_time() - c0
                reached[i, k] = r.reached
                paths[name].append(r.path)
                if r.reached:
                    length[i, k] = r.length
                    clear[i, k] = r.min_clearance - sc.particle_radius
                    turn[i, k], kap[i, k] = path_curvature(r.path)
    loop = {}
    n_loop = min(params.loop_used, len(scenes))
    speed, settle = (1e-3, 1.5) if params.quick else (params.speed, 3.0)
    for i, name in enumerate(names):
        ok = [k for k in range(n_loop) if reached[i, k]]
        for c in CONTROLLERS:
            sc_ok, p_ok = [scenes[k] for k in ok], [paths[name][k] for k in ok]
            loop[name, c] = _closed_loop(sc_ok, p_ok, c, speed, settle) if ok else {}
    return Result(
        params, scenes, paths, reached, length, shortest, clear, tsec, tcpu, turn, kap, loop
    )


def tables(result: Result) -> dict[str, dict[str, Any]]:
    """Per-scene table (one row per scene and planner) and the closed-loop table."""
    names = result.params.planners
    k = result.reached.shape[1]
    per = {
        "scene": np.tile([s.name for s in result.scenes], len(names)),
        "planner": np.repeat(names, k),
        "reached": result.reached.ravel(),
        "length_mm": result.length.ravel() * 1e3,
        "shortest_mm": np.tile(result.shortest, len(names)) * 1e3,
        "clearance_um": result.clearance.ravel() * 1e6,
        "time_ms": result.time_s.ravel() * 1e3,
        "cpu_ms": result.cpu_s.ravel() * 1e3,
        "turning_rad": result.turning.ravel(),
        "curvature_peak_per_mm": result.curvature_peak.ravel() * 1e-3,
    }
    rows: dict[str, list] = {
        "planner": [],
        "controller": [],
        "run": [],
        "reached": [],
        "collided": [],
        "max_dev_um": [],
        "ise_mm2s": [],
    }
    for (p, c), d in result.loop.items():
        for j in range(len(d.get("reached", []))):
            rows["planner"].append(p)
            rows["controller"].append(c)
            rows["run"].append(j)
            rows["reached"].append(bool(d["reached"][j]))
            rows["collided"].append(bool(d["collided"][j]))
            rows["max_dev_um"].append(float(d["max_dev_m"][j] * 1e6))
            rows["ise_mm2s"].append(float(d["ise_m2s"][j] * 1e6))
    return {"planners": per, "closed_loop": {k2: np.asarray(v) for k2, v in rows.items()}}


# ---------------------------------------------------------------------- statistics
def stats(result: Result) -> dict[str, dict[str, float]]:
    """Per planner: success rate and CI, medians of ratio, clearance, time, curvature.

    Times in ms, clearances in µm, curvature in 1/mm (the report's units).
    """
    from magcarrier.sweep.summary import wilson

    out = {}
    n = result.reached.shape[1]
    for i, name in enumerate(result.params.planners):
        k = int(result.reached[i].sum())
        lo, hi = wilson(k, n)
        ratio = result.length[i] / result.shortest
        out[name] = {
            "success": k / n,
            "success_lo": float(lo),
            "success_hi": float(hi),
            "ratio_med": float(np.nanmedian(ratio)),
            "ratio_p95": float(np.nanpercentile(ratio, 95)),
            "clear_med_um": float(np.nanmedian(result.clearance[i]) * 1e6),
            "clear_min_um": float(np.nanmin(result.clearance[i]) * 1e6),
            "time_med_ms": float(np.median(result.time_s[i]) * 1e3),
            "time_p95_ms": float(np.percentile(result.time_s[i], 95) * 1e3),
            "cpu_med_ms": float(np.median(result.cpu_s[i]) * 1e3),
            "turn_med": float(np.nanmedian(result.turning[i])),
            "kappa_med_per_mm": float(np.nanmedian(result.curvature_peak[i]) * 1e-3),
            "paper_ms": float(result.time_s[i, 0] * 1e3),
        }
    return out


def loop_stats(result: Result) -> dict[tuple[str, str], dict[str, float]]:
    """Per (planner, controller): closed-loop success rate and CI, mean max deviation and CI (µm).

    ``{"n": 0}`` where the planner reached none of the tracked scenes.
    """
    from magcarrier.sweep.summary import mean_ci, wilson

    out = {}
    for key, d in result.loop.items():
        if not d:
            out[key] = {"n": 0}
            continue
        ok = d["reached"] & ~d["collided"]
        lo, hi = wilson(int(ok.sum()), ok.size)
        m, mlo, mhi = mean_ci(d["max_dev_m"] * 1e6)
        out[key] = {
            "n": int(ok.size),
            "success": float(ok.mean()),
            "success_lo": float(lo),
            "success_hi": float(hi),
            "maxdev_um": m,
            "maxdev_lo": mlo,
            "maxdev_hi": mhi,
            "collisions": int(d["collided"].sum()),
        }
    return out


SUCCESS_TARGET = 0.99
"""Success rate over the scenes a planner must reach."""

CPU_TARGET_MS = 50.0
"""Median planning CPU time a planner must stay within, ms."""


def meeting_targets(result: Result) -> list[str]:
    """Planners meeting both targets (:data:`SUCCESS_TARGET`, :data:`CPU_TARGET_MS`)."""
    # the time target is judged on CPU time: the wall clock also counts waiting for a core
    st = stats(result)
    return [
        p
        for p, s in st.items()
        if s["success"] >= SUCCESS_TARGET and s["cpu_med_ms"] <= CPU_TARGET_MS
    ]


@dataclass(frozen=True)
class Recommendation:
    """Which planner is best by each criterion, chosen from the measured numbers.

    Parameters
    ----------
    fastest : str
        Lowest median planning time.
    shortest : str
        Lowest median ratio of path length to the shortest feasible path.
    clearest : str
        Largest median clearance beyond the particle radius.
    smoothest : str
        Lowest median peak curvature.
    most_reliable : str
        Highest success rate (ties: the faster).
    tracked : dict of str to str
        Per controller with closed-loop runs: the planner whose paths it follows best
        (highest success, ties: the lower mean max deviation).
    """

    fastest: str
    shortest: str
    clearest: str
    smoothest: str
    most_reliable: str
    tracked: dict[str, str]


def recommend(result: Result) -> Recommendation:
    """The best planner by each criterion (see :class:`Recommendation`)."""
    st = stats(result)
    lp = loop_stats(result)
    names = list(st)
    tracked = {}
    for c in CONTROLLERS:
        have = [p for p in names if lp.get((p, c), {}).get("n", 0)]
        if have:
            tracked[c] = max(have, key=lambda p: (lp[p, c]["success"], -lp[p, c]["maxdev_um"]))
    return Recommendation(
        fastest=min(names, key=lambda p: st[p]["time_med_ms"]),
        shortest=min(names, key=lambda p: st[p]["ratio_med"]),
        clearest=max(names, key=lambda p: st[p]["clear_med_um"]),
        smoothest=min(names, key=lambda p: st[p]["kappa_med_per_mm"]),
        most_reliable=max(names, key=lambda p: (st[p]["success"], -st[p]["time_med_ms"])),
        tracked=tracked,
    )
