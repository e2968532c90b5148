"""Fig 15: steady-state error near the reservoir wall, PID vs A-NPID.

Goal 0.6 mm from the +x wall (``data/scenes/wall_goal.toml``) where the meniscus acts, at
the paper's experimental average speeds (:data:`magcarrier.paper.EXPERIMENT_SPEEDS`), for
three gain sets (hand gains with the paper's MIT rule, the same hand gains with the
normalised MIT rule, DE-tuned gains), meniscus on and off, 1 µm measurement noise, 30 fps,
one frame latency, and plant/actuator variants (:func:`default_scenarios`). The
configurations, their runs (:func:`fig15`) and the side studies (:func:`gap_conditions`,
:func:`normalized_sensitivity`) are :mod:`magcarrier.analysis.wall_sse`, re-exported here
with its row helpers; the meniscus at the goal is
:func:`magcarrier.control.meniscus_load.wall_meniscus`.

:func:`run` (``Params`` → :class:`Result`) runs them; :func:`tables` and :func:`summary`
give its numbers; the report rows, notes and figures (beside
:data:`magcarrier.paper.FIG15_PAPER_SSE_UM`) are :mod:`magcarrier.reporting.sections.steady_state`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.analysis.gain_sets import gain_set
from magcarrier.analysis.wall_sse import (
    FIG15_GAIN_SETS,
    FIG15_SPEEDS,
    RUNAWAY_UM,
    Fig15Row,
    Fig15Scenario,
    Gap,
    Sensitivity,
    default_scenarios,
    fig15,
    find_row,
    gap_conditions,
    is_runaway,
    normalized_beats_pid,
    normalized_sensitivity,
)
from magcarrier.control.meniscus_load import WallMeniscus, wall_meniscus
from magcarrier.control.simulator import SimResult, System
from magcarrier.validation import require_int

__all__ = [
    "FIG15_GAIN_SETS",
    "FIG15_SPEEDS",
    "GAP_KIS",
    "GAP_STRENGTHS",
    "NORMALIZED_RUN",
    "RUNAWAY_UM",
    "Fig15Row",
    "Fig15Scenario",
    "Params",
    "Result",
    "default_scenarios",
    "fig15",
    "find_row",
    "gap_conditions",
    "is_runaway",
    "normalized_beats_pid",
    "normalized_sensitivity",
    "run",
    "summary",
    "tables",
]

NORMALIZED_RUN = "paper model/hand_normalized/anpid/on"
"""Key of the run whose adapted gains the report quotes (normalised MIT rule, meniscus on)."""

_MIT_RUN = "paper model/hand/anpid/on"

GAP_STRENGTHS = (1.0, 3.0)
"""Meniscus strengths of the full run's gap-condition study."""

GAP_KIS = (0.2, 0.05)
"""Initial k_i (loop units, 1/s²) of the full run's gap-condition study."""


@dataclass(frozen=True)
class Params:
    """Inputs of Fig 15.

    Parameters
    ----------
    quick : bool
        Small run for tests: 58 µm/s only, the two hand gain sets, 1 s at the goal, the
        quick scenarios, one seed, no side studies.
    n_seeds : int
        Noise seeds per speed of the full run (>= 1; the SSE is their mean).
    """

    quick: bool = False
    n_seeds: int = 5

    def __post_init__(self) -> None:
        require_int("n_seeds", self.n_seeds, minimum=1, maximum=1000)


@dataclass(frozen=True, eq=False)
class Result:
    """Everything the ``08_steady_state`` notebook reports.

    Parameters
    ----------
    scene : Scene
        The wall-goal scene.
    path : ndarray, shape (n, 2)
        Its planned path, m.
    rows : list of Fig15Row
        SSE per configuration (µm).
    runs : dict of str to SimResult
        The runs, keyed ``"<scenario>/<gains>/<controller>/<on|off>"``.
    sensitivity : list of (float, float, tuple of float)
        ``(γ scale, α m², SSE µm per speed)`` (empty in quick mode).
    gap : list of (float, float, tuple of float, tuple of float)
        ``(meniscus strength, k_i 1/s², PID SSE µm, A-NPID SSE µm per speed)`` (empty in quick mode).
    wall : WallMeniscus
        The meniscus at the goal in closed-form terms.
    scale : float
        The paper system's output scale (A per loop unit).
    speeds : tuple of float
        The speeds of the SSE rows, m/s.
    """

    scene: Any
    path: NDArray[np.float64]
    rows: list[Fig15Row]
    runs: dict[str, SimResult]
    sensitivity: Sensitivity
    gap: Gap
    wall: WallMeniscus
    scale: float
    speeds: tuple[float, ...] = FIG15_SPEEDS

    @property
    def hand(self) -> dict[str, Any]:
        """The hand gain set's linear part (loop units)."""
        return gain_set("hand", "pid")

    @property
    def tuned(self) -> dict[str, Any]:
        """The tuned gain set's linear part (loop units)."""
        return gain_set("tuned", "pid")

    @property
    def ramp_lag(self) -> NDArray[np.float64]:
        """Lag of the hand-gain PI loop behind the ramping meniscus load at each of
        :data:`FIG15_SPEEDS`, m, shape (3,)."""
        return self.wall.ramp_lag(np.array(FIG15_SPEEDS), self.hand["ki"])

    @property
    def normalized_adaptation(self) -> tuple[float, float]:
        """What the normalised MIT rule made of the hand gains (:data:`NORMALIZED_RUN`, run 0):
        the final ``k_i`` (loop units, 1/s²) and the fraction of the time (both axes) that
        ``k_p`` sat at 0 or at its bound ``gain_max``."""
        g = self.runs[NORMALIZED_RUN].gains
        kp = g["kp"][:, 0] / self.scale
        kp_max = gain_set("hand_normalized")["gain_max"]
        # 1e-9 loop units: the projection clips k_p onto the bound, up to round-off
        at_bound = (kp <= 0.0 + 1e-9) | (kp >= kp_max - 1e-9)
        return float(g["ki"][-1, 0, 0] / self.scale), float(np.mean(at_bound))

    @property
    def mit_ki_excursion(self) -> tuple[float, float] | None:
        """How far the paper's MIT rule moves ``k_i`` from the hand start (paper model,
        meniscus on, run 0): the time it first leaves ±50 % of its start (s; inf: never
        within the run) and its largest value over the start. None without that run or
        when ``k_i`` starts at 0."""
        if _MIT_RUN not in self.runs:
            return None
        run = self.runs[_MIT_RUN]
        ki = run.gains["ki"][:, 0, 0]
        if ki[0] == 0:
            return None
        far = np.flatnonzero(np.abs(ki / ki[0] - 1) > 0.5)
        return (float(run.t[far[0]]) if far.size else float("inf"), float(np.max(ki) / ki[0]))


def run(params: Params | None = None) -> Result:
    """Run Fig 15 (and, unless ``params.quick``, the sensitivity and gap-condition studies).

    Returns
    -------
    Result
    """
    params = params or Params()
    if params.quick:
        speeds: tuple[float, ...] = (58e-6,)
        scene, path, rows, runs = fig15(
            speeds=speeds,
            gain_sets=("hand", "hand_normalized"),
            settle_time=1.0,
            scenarios=default_scenarios(quick=True),
        )
        sens: Sensitivity = []
        gap: Gap = []
    else:
        speeds = FIG15_SPEEDS
        scene, path, rows, runs = fig15(n_seeds=params.n_seeds)
        sens = normalized_sensitivity()
        gap = gap_conditions(strengths=GAP_STRENGTHS, kis=GAP_KIS)
    scale = System.build("paper").output_scale
    wall = wall_meniscus(scene.goal, path)
    return Result(scene, path, rows, runs, sens, gap, wall, scale, speeds)


def tables(res: Result) -> dict[str, dict[str, NDArray]]:
    """CSV columns: SSE per configuration and speed, and (full run) the side studies.

    Parameters
    ----------
    res : Result

    Returns
    -------
    dict
        ``fig15_sse`` (µm/s, µm, mm²·s) and, when present,
        ``fig15_normalized_sensitivity`` and ``fig15_gap_conditions`` (µm).
    """
    cols: dict[str, list] = {k: [] for k in ("speed_um_per_s", "scenario", "gains", "controller", "meniscus",
                                              "sse_um", "sse_sd_um", "ise_mm2s", "reached", "diverged")}  # fmt: skip
    for r in res.rows:
        per_speed = (r.speeds, r.sse_um, r.sse_sd_um, r.ise_mm2s, r.reached, r.diverged)
        for v, s, sd, i, ok, d in zip(*per_speed, strict=True):
            vals = (v * 1e6, r.scenario, r.gains, r.controller, r.meniscus, s, sd, i, ok, d)
            for k, val in zip(cols, vals, strict=True):
                cols[k].append(val)
    out: dict[str, dict[str, NDArray]] = {"fig15_sse": {k: np.array(v) for k, v in cols.items()}}
    sens, gap = res.sensitivity, res.gap
    if sens:
        out["fig15_normalized_sensitivity"] = {
            "gamma_scale": np.array([g for g, _, _ in sens]),
            "alpha_m2": np.array([a for _, a, _ in sens]),
            **{f"sse_um_{v * 1e6:.0f}um_per_s": np.array([s[i] for _, _, s in sens]) for i, v in enumerate(FIG15_SPEEDS)},
        }  # fmt: skip
    if gap:
        out["fig15_gap_conditions"] = {
            "meniscus_strength": np.array([r[0] for r in gap]),
            "ki_loop_per_s2": np.array([r[1] for r in gap]),
            **{f"pid_sse_um_{v * 1e6:.0f}um_per_s": np.array([r[2][i] for r in gap]) for i, v in enumerate(FIG15_SPEEDS)},
            **{f"anpid_sse_um_{v * 1e6:.0f}um_per_s": np.array([r[3][i] for r in gap]) for i, v in enumerate(FIG15_SPEEDS)},
        }  # fmt: skip
    return out


def summary(res: Result) -> str:
    """A printable digest of the run.

    Parameters
    ----------
    res : Result

    Returns
    -------
    str
        One line on the meniscus at the goal (nN, mm/s, 1/s, nN/mm, µm), one per SSE row
        (µm ± standard deviation over the seeds), one per side-study point.
    """
    wall = res.wall
    lines = [
        f"meniscus at the goal: |F| = {np.linalg.norm(wall.force) * 1e9:.2f} nN, drift {wall.drift_speed * 1e3:.2f} mm/s, "
        f"K_xx/c = {wall.stiffness_rate:.3f} 1/s, dF/ds = {wall.force_gradient_along_path * 1e3:.3g} nN/mm, "
        f"ramp lag {np.round(res.ramp_lag * 1e6, 1)} µm"
    ]  # fmt: skip
    for r in res.rows:
        lines.append(f"{r.scenario[:46]:46s} {r.gains:16s} {r.controller:6s} {'on ' if r.meniscus else 'off'} "
                     f"{np.round(r.sse_um, 2)} ± {np.round(r.sse_sd_um, 2)}")  # fmt: skip
    for g, a, s in res.sensitivity:
        lines.append(f"normalised A-NPID, gamma x {g} alpha {a} {np.round(s, 2)}")
    for st, ki, sp, sa in res.gap:
        lines.append(
            f"meniscus x{st:g}, k_i {ki:g}: PID {np.round(sp, 1)}  normalised A-NPID {np.round(sa, 2)}"
        )
    return "\n".join(lines)
