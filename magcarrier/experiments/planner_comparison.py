"""Planner comparison (issue 16): APF vs fast marching vs grid search, open and closed loop.

:func:`run` plans ``n_scenes`` seeded random vessel scenes
(:func:`magcarrier.planning.scene.random_scene`, all solvable by construction) plus the
paper scene with every planner and measures, per scene and planner: success (status
``"reached"``, the path checked collision-free), path length against the shortest
feasible path (grid search with zero clearance weight and zero margin, within ~3 % of
the true shortest path: ``tests/test_planners_grid_fmm.py``), minimum clearance beyond
the particle radius, curvature (total turning angle, and the peak ``|Δθ|/Δs`` on the
path resampled every 20 µm: a polyline's corner counts as its angle over 20 µm), and
planning time (wall clock and thread CPU time of one plan, this machine). Then the closed loop: the paths of the first ``closed_loop_scenes``
scenes (the paper scene first) are timed at ``speed`` and tracked by A-NPID (tuned gains)
and by the MPC on the paper plant with the wall meniscus and 1 µm measurement noise (one
seed per scene); success = goal reached without touching a clot or wall.

:func:`section` states which planner to use when, computed from these numbers.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.planning.planners import PLANNERS, plan
from magcarrier.planning.scene import Scene, random_scene, scene_path
from magcarrier.reporting.report import Row
from magcarrier.validation import require, require_int, require_positive

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["Params", "Result", "figures", "run", "section", "tables"]

CONTROLLERS = ("anpid", "mpc")
"""Controllers of the closed-loop part."""


@dataclass(frozen=True)
class Params:
    """Inputs of the planner comparison.

    Parameters
    ----------
    n_scenes : int
        Random scenes (seeds ``0 .. n_scenes-1``), >= 1; the issue asks for >= 200.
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


def _curvature(path: NDArray[np.float64]) -> tuple[float, float]:
    """Total turning (rad) and the peak |Δθ|/Δs (1/m) at 20 µm spacing."""
    from magcarrier.planning.trajectory import arc_length, resample_path

    total = float(arc_length(path)[-1])
    if path.shape[0] < 3 or total <= 0:
        return 0.0, 0.0
    n = max(3, math.ceil(total / 20e-6) + 1)
    p = resample_path(path, n)
    d = np.diff(p, axis=0)
    th = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    dth = np.abs(np.diff(th))
    ds = np.hypot(d[:, 0], d[:, 1])
    kappa = dth / np.maximum(0.5 * (ds[1:] + ds[:-1]), 1e-12)
    return float(dth.sum()), float(kappa.max())


def _closed_loop(
    scenes: list[Scene],
    paths: list[NDArray[np.float64]],
    controller: str,
    speed: float,
    settle: float = 3.0,
) -> dict[str, NDArray]:
    from magcarrier.control.disturbances import Disturbances, Meniscus
    from magcarrier.control.mpc import MPC
    from magcarrier.control.simulator import System, simulate
    from magcarrier.control.tuning import controller_from_gains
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
                    turn[i, k], kap[i, k] = _curvature(r.path)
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


# ---------------------------------------------------------------------- report
def _stats(result: Result) -> dict[str, dict[str, float]]:
    """Per planner: success rate and CI, medians of ratio, clearance, time, curvature."""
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


def _loop_stats(result: Result) -> dict[tuple[str, str], dict[str, float]]:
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


def recommendation(result: Result) -> list[str]:
    """Sentences saying which planner to use when, chosen from the measured numbers."""
    st = _stats(result)
    lp = _loop_stats(result)
    names = list(st)
    fast = min(names, key=lambda p: st[p]["time_med_ms"])
    short = min(names, key=lambda p: st[p]["ratio_med"])
    safe = max(names, key=lambda p: st[p]["clear_med_um"])
    smooth = min(names, key=lambda p: st[p]["kappa_med_per_mm"])
    reliable = max(names, key=lambda p: (st[p]["success"], -st[p]["time_med_ms"]))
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
    for c in CONTROLLERS:
        have = [p for p in names if lp.get((p, c), {}).get("n", 0)]
        if have:
            best = max(have, key=lambda p: (lp[p, c]["success"], -lp[p, c]["maxdev_um"]))
            out.append(
                f"Tracked by {c}: **{best}**'s paths are followed best "
                f"({lp[best, c]['success'] * 100:.0f} % success, mean max deviation "
                f"{lp[best, c]['maxdev_um']:.1f} µm over {lp[best, c]['n']} scenes)."
            )
    return out


def section(result: Result) -> tuple[list[Row], str]:
    """Report rows per planner and the notes (targets, recommendation)."""
    st = _stats(result)
    lp = _loop_stats(result)
    n = result.reached.shape[1]
    rows: list[Row] = []
    for p, s in st.items():
        rows += [
            Row(
                "issue 16",
                f"{p}: success on {n} scenes",
                "—",
                s["success"] * 100,
                "%",
                f"95 % CI {s['success_lo'] * 100:.1f}–{s['success_hi'] * 100:.1f} %; target >= 99 %",
            ),
            Row(
                "issue 16",
                f"{p}: planning time, median",
                "—",
                s["time_med_ms"],
                "ms",
                f"p95 {s['time_p95_ms']:.1f} ms; CPU median {s['cpu_med_ms']:.1f} ms; paper scene "
                f"{s['paper_ms']:.1f} ms; target <= 50 ms"
                + (" (APF <= 5 ms)" if p == "apf" else ""),
            ),
            Row(
                "issue 16",
                f"{p}: path length / shortest feasible, median",
                "—",
                s["ratio_med"],
                "",
                f"p95 {s['ratio_p95']:.3f}",
            ),
            Row(
                "issue 16",
                f"{p}: min clearance beyond the particle radius, median",
                "—",
                s["clear_med_um"],
                "µm",
                f"smallest {s['clear_min_um']:.1f} µm",
            ),
            Row(
                "issue 16",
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
                    "issue 16",
                    f"{p} path tracked by {c}: success",
                    "—",
                    s["success"] * 100,
                    "%",
                    f"{s['n']} scenes, 95 % CI {s['success_lo'] * 100:.0f}–{s['success_hi'] * 100:.0f} %; "
                    f"max deviation {s['maxdev_um']:.1f} µm (95 % CI {s['maxdev_lo']:.1f}–{s['maxdev_hi']:.1f})",
                )
            )
    # the time target is judged on CPU time: the wall clock also counts waiting for a core
    met = [p for p, s in st.items() if s["success"] >= 0.99 and s["cpu_med_ms"] <= 50.0]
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


def figures(result: Result) -> dict[str, Figure]:
    """The paper scene with each planner's path; distributions; closed-loop outcome."""
    from magcarrier.plotting import planner_comparison as pl

    names = list(result.params.planners)
    lp = _loop_stats(result)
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
