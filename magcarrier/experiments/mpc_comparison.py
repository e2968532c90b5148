"""MPC vs PID vs A-NPID (issue 16) on Fig 8's tracking tests and Fig 15's wall test.

:func:`run` simulates, for every test, the three controllers on the same seeds
(common random numbers: run ``j`` of every controller sees the same measurement noise):

* **Fig 8 tests** (paper scene's APF path, paper plant, no meniscus as in the paper's
  simulation, 1 µm measurement noise so that seeds differ): A = hand gains at 1 mm/s,
  B = hand gains at 250 µm/s, C = tuned gains at 1 mm/s. PID is the gain set's linear
  part, A-NPID the whole set; the MPC has its documented defaults in every test.
* **Fig 15 wall test** (the ``wall_goal`` scene, goal against the wall, meniscus on,
  1 µm noise) at the paper's experimental speeds, tuned gains.

Metrics per run (:mod:`magcarrier.control.metrics`): ISE (x + y), steady-state error
(mean distance to the goal over the last second), maximum deviation from the reference,
success (goal reached without contact). Per test and controller: mean and 95 % Student-t
interval over the seeds, success with a 95 % Wilson interval. The MPC runs without a
wall-clock time limit (offline: a time-limited solve is not reproducible).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from magcarrier import paper
from magcarrier.reporting.report import Row
from magcarrier.validation import require, require_int, require_positive

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["CONTROLLERS", "Params", "Result", "figures", "run", "section", "tables"]

CONTROLLERS = ("pid", "anpid", "mpc")

QUICK_WALL_SPEED = 1e-3
"""Wall-test speed in quick mode, m/s (a 3 s reference instead of a minute)."""

FIG8_TESTS = (("A", 1e-3, "hand"), ("B", 250e-6, "hand"), ("C", 1e-3, "tuned"))
"""Fig 8's tests: label, average speed (m/s), gain set."""


@dataclass(frozen=True)
class Params:
    """Inputs of the MPC comparison.

    Parameters
    ----------
    n_seeds : int
        Noise seeds per test and controller (>= 2; the brief asks for >= 20).
    quick : bool
        Test mode: 3 seeds, test C and the wall test at :data:`QUICK_WALL_SPEED` only,
        1.5 s settling.
    noise_std : float
        Measurement noise, m (> 0).
    wall_speeds : tuple of float
        Speeds of the wall test, m/s (default the paper's experimental speeds).
    settle_time : float
        Time held at the goal after the reference ends, s (> 1: the SSE window is 1 s).
    """

    n_seeds: int = 20
    quick: bool = False
    noise_std: float = 1e-6
    wall_speeds: tuple[float, ...] = paper.EXPERIMENT_SPEEDS
    settle_time: float = 3.0

    def __post_init__(self) -> None:
        require_int("n_seeds", self.n_seeds, minimum=2, maximum=10_000)
        require_positive("noise_std", self.noise_std)
        require(
            len(self.wall_speeds) >= 1 and all(v > 0 for v in self.wall_speeds),
            "wall_speeds",
            self.wall_speeds,
            "a non-empty tuple of speeds > 0 (m/s)",
        )
        require(self.settle_time > 1.0, "settle_time", self.settle_time, "> 1 s")

    @property
    def seeds_used(self) -> int:
        """Seeds run (3 in quick mode)."""
        return 3 if self.quick else self.n_seeds


@dataclass(frozen=True, eq=False)
class Result:
    """Per test (label) and controller: per-seed metrics (SI) and one example run.

    ``metrics[label][controller]`` holds arrays of shape (n_seeds,): ``ise_m2s``,
    ``sse_m``, ``max_dev_m``, ``success``; ``example[label][controller]`` the time
    (s) and distance to the reference (m) of seed 0.
    """

    params: Params
    labels: list[str]
    descriptions: dict[str, str]
    metrics: dict[str, dict[str, dict[str, NDArray]]]
    example: dict[str, dict[str, tuple[NDArray, NDArray]]]


def _controller(kind: str, gains: str, system: Any) -> Any:
    from magcarrier.control.mpc import MPC
    from magcarrier.control.tuning import controller_from_gains
    from magcarrier.experiments._common import gain_set

    if kind == "mpc":
        return MPC.for_system(system, time_limit=math.inf)
    return controller_from_gains(kind, gain_set(gains, kind), system)


def _test(scene: Any, trajs: list, gains: str, dist: Any, seeds: list[int], settle: float):
    from magcarrier.control.simulator import System, simulate

    system = System.build("paper")
    out, ex = {}, {}
    for kind in CONTROLLERS:
        res = simulate(
            trajs,
            _controller(kind, gains, system),
            system,
            disturbances=dist,
            seed=seeds,
            settle_time=settle,
        )
        m = res.metrics(scene)
        out[kind] = {
            "ise_m2s": m.ise.sum(axis=-1),
            "sse_m": m.sse,
            "max_dev_m": m.max_dev,
            "success": m.reached & ~m.collided,
        }
        err = np.hypot(*(res.pos[:, 0] - res.ref[:, 0]).T)
        ex[kind] = (res.t, err)
    return out, ex


def run(params: Params) -> Result:
    """Simulate every test for every controller on the same seeds."""
    from magcarrier.control.disturbances import Disturbances, Meniscus
    from magcarrier.experiments._common import planned
    from magcarrier.planning.trajectory import Trajectory

    n = params.seeds_used
    settle = 1.5 if params.quick else params.settle_time
    seeds = list(range(n))
    labels, desc, metrics, example = [], {}, {}, {}
    scene, path = planned("paper")
    noise = Disturbances(noise_std=params.noise_std)
    tests = [t for t in FIG8_TESTS if not params.quick or t[0] == "C"]
    for label, speed, gains in tests:
        key = f"Fig 8 {label}"
        traj = Trajectory.from_path(path, speed=speed)
        metrics[key], example[key] = _test(scene, [traj] * n, gains, noise, seeds, settle)
        labels.append(key)
        desc[key] = f"paper path, {speed * 1e6:.0f} µm/s, {gains} gains, no meniscus"
    wall, wpath = planned("wall_goal")
    men = Disturbances(meniscus=Meniscus(), noise_std=params.noise_std)
    speeds = (QUICK_WALL_SPEED,) if params.quick else params.wall_speeds
    for v in speeds:
        key = f"Fig 15 wall {v * 1e6:.0f} µm/s"
        traj = Trajectory.from_path(wpath, speed=v)
        metrics[key], example[key] = _test(wall, [traj] * n, "tuned", men, seeds, settle)
        labels.append(key)
        desc[key] = f"wall_goal path, {v * 1e6:.0f} µm/s, tuned gains, meniscus on"
    return Result(params, labels, desc, metrics, example)


# ---------------------------------------------------------------------- report
_SCALES = {"ise_m2s": (1e6, "mm²·s"), "sse_m": (1e6, "µm"), "max_dev_m": (1e6, "µm")}
_NAMES = {"ise_m2s": "ISE", "sse_m": "steady-state error", "max_dev_m": "max deviation"}


def stats(result: Result) -> dict[str, dict[str, dict[str, float]]]:
    """``[label][controller]``: mean/lo/hi of each metric (edge units) and success."""
    from magcarrier.sweep.summary import mean_ci, wilson

    out: dict[str, dict[str, dict[str, float]]] = {}
    for label in result.labels:
        out[label] = {}
        for c, d in result.metrics[label].items():
            s: dict[str, float] = {}
            for k, (scale, _) in _SCALES.items():
                s[k], s[k + "_lo"], s[k + "_hi"] = mean_ci(d[k] * scale)
            ok = d["success"]
            s["success"] = float(ok.mean())
            s["success_lo"], s["success_hi"] = (float(v) for v in wilson(int(ok.sum()), ok.size))
            s["n"] = float(ok.size)
            out[label][c] = s
    return out


def verdicts(result: Result) -> list[str]:
    """Per test: the controller with the lowest steady-state error and whether its 95 %
    interval separates from the others'."""
    st = stats(result)
    lines = []
    for label in result.labels:
        s = st[label]
        best = min(s, key=lambda c: s[c]["sse_m"])
        others = [c for c in s if c != best]
        sep = all(s[best]["sse_m_hi"] < s[c]["sse_m_lo"] for c in others)
        ratio = {c: s[c]["sse_m"] / s[best]["sse_m"] for c in others if s[best]["sse_m"] > 0}
        lines.append(
            f"{label} ({result.descriptions[label]}): lowest steady-state error **{best}** "
            f"({s[best]['sse_m']:.2f} µm, 95 % CI {s[best]['sse_m_lo']:.2f}–{s[best]['sse_m_hi']:.2f}); "
            + ", ".join(f"{c} {s[c]['sse_m']:.2f} µm ({ratio[c]:.1f}×)" for c in ratio)
            + ("; intervals separate." if sep else "; intervals overlap.")
        )
    return lines


def section(result: Result) -> tuple[list[Row], str]:
    """Rows per test, controller and metric; notes with the per-test verdicts."""
    st = stats(result)
    rows: list[Row] = []
    for label in result.labels:
        for c, s in st[label].items():
            for k, (_, unit) in _SCALES.items():
                rows.append(
                    Row(
                        label,
                        f"{c}: {_NAMES[k]} (mean of {int(s['n'])} seeds)",
                        "—",
                        s[k],
                        unit,
                        f"95 % CI {s[k + '_lo']:.3g}–{s[k + '_hi']:.3g}",
                    )
                )
            rows.append(
                Row(
                    label,
                    f"{c}: success",
                    "—",
                    s["success"] * 100,
                    "%",
                    f"95 % CI {s['success_lo'] * 100:.0f}–{s['success_hi'] * 100:.0f} %",
                )
            )
    n = result.params.seeds_used
    notes = [
        f"{n} seeds per test and controller, the same seeds for every controller; paper "
        f"plant at 30 frames/s with one frame of latency, {result.params.noise_std * 1e6:g} µm "
        "measurement noise. The paper's MPC is future work: these rows have no paper value.",
        *[f"- {v}" for v in verdicts(result)],
    ]
    return rows, "\n".join(notes)


def tables(result: Result) -> dict[str, dict[str, Any]]:
    """One row per test, controller and seed (edge units)."""
    cols: dict[str, list] = {
        "test": [],
        "controller": [],
        "seed": [],
        "ise_mm2s": [],
        "sse_um": [],
        "max_dev_um": [],
        "success": [],
    }
    for label in result.labels:
        for c, d in result.metrics[label].items():
            for j in range(d["sse_m"].size):
                cols["test"].append(label)
                cols["controller"].append(c)
                cols["seed"].append(j)
                cols["ise_mm2s"].append(float(d["ise_m2s"][j] * 1e6))
                cols["sse_um"].append(float(d["sse_m"][j] * 1e6))
                cols["max_dev_um"].append(float(d["max_dev_m"][j] * 1e6))
                cols["success"].append(bool(d["success"][j]))
    return {"mpc_comparison": {k: np.asarray(v) for k, v in cols.items()}}


def figures(result: Result) -> dict[str, Figure]:
    """Bars with 95 % intervals per test; the error over time of seed 0."""
    from magcarrier.plotting import mpc_comparison as pl

    st = stats(result)
    return {
        "mpc_comparison": pl.plot_mpc_comparison(
            result.labels,
            list(CONTROLLERS),
            st,
            {k: f"{_NAMES[k]} ({u})" for k, (_, u) in _SCALES.items()},
        ),
        "mpc_tracking_error": pl.plot_mpc_tracking_error(
            {label: result.example[label] for label in result.labels}
        ),
    }
