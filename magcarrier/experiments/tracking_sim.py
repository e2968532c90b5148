"""Fig 8: simulated tracking of the planned path with the A-NPID on the paper's plant.

Three tests on the paper scene's APF path, A-NPID on the paper's plant model (Eq 28), no
disturbances (the paper's simulation): A/D hand gains at 1 mm/s, B/E the same gains at
250 µm/s (the path played :data:`magcarrier.paper.FIG8_DURATION_RATIO` times slower),
C/F gains tuned by differential evolution (``data/gains/anpid_tuned.json``) at 1 mm/s.

:func:`run` → :class:`Result`; :func:`tables` gives the CSV columns. The report rows
(ISE beside :data:`magcarrier.paper.FIG8_PAPER_ISE`, SSE, deviations, the ISE ratio B/A),
notes and the tracking and gain figures are :mod:`magcarrier.reporting.sections.tracking_sim`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier.control.gains import controller_from_gains
from magcarrier.control.metrics import Metrics
from magcarrier.control.simulator import SimResult, System, simulate
from magcarrier.experiments._common import gain_set, planned
from magcarrier.experiments.params import check_fields

__all__ = ["TESTS", "Fig8Test", "Params", "Result", "run", "tables"]

TESTS = (("A", 1e-3, "hand"), ("B", 250e-6, "hand"), ("C", 1e-3, "tuned"))
"""``(label, speed m/s, gain set)`` of the three tests."""


@dataclass(frozen=True)
class Params:
    """Inputs of Fig 8.

    Parameters
    ----------
    quick : bool
        Settle 1 s at the goal instead of 3 s (for tests).
    model : {"paper", "full"}
        Plant model level.
    """

    quick: bool = False
    model: str = "paper"

    def __post_init__(self) -> None:
        check_fields(self, choices={"model": ("paper", "full")})

    @property
    def settle_time(self) -> float:
        """Time held at the goal after the reference ends, s."""
        return 1.0 if self.quick else 3.0


@dataclass(frozen=True, eq=False)
class Fig8Test:
    """One Fig 8 test: its label, speed (m/s), gain set, the run, its metrics, and the
    duration of its reference (s; the run adds the settling time)."""

    label: str
    speed: float
    gains: str
    result: SimResult
    metrics: Metrics
    ref_duration: float = float("nan")

    @property
    def gain_change(self) -> dict[str, tuple[float, float]]:
        """How far the adaptive gains moved over the run, relative to their start.

        Returns
        -------
        dict of str to (float, float)
            ``"kp"``, ``"ki"``, ``"kd"`` → least and greatest ``gain / start − 1`` over
            the run and both axes (first particle), %. A gain starting at 0 has no
            relative change and is left out.
        """
        out = {}
        for g in ("kp", "ki", "kd"):
            a = self.result.gains[g][:, 0, :]
            a0 = a[0]
            if np.any(a0 == 0):
                continue
            rel = (a / a0 - 1.0) * 100
            out[g] = (float(rel.min()), float(rel.max()))
        return out


@dataclass(frozen=True, eq=False)
class Result:
    """The three tests on the paper scene.

    Attributes
    ----------
    params : Params
    scene : Scene
        The paper scene.
    path : ndarray, shape (n, 2)
        Its APF path, m.
    tests : list of Fig8Test
        Tests A, B, C.
    scale : float
        The system's output scale (A per loop unit): gains / scale are in loop units.
    """

    params: Params
    scene: Any
    path: NDArray[np.float64]
    tests: list[Fig8Test]
    scale: float


def run(params: Params | None = None) -> Result:
    """Run the three Fig 8 tests.

    Returns
    -------
    Result
    """
    from magcarrier.planning.trajectory import Trajectory

    params = params or Params()
    # one path for all three tests (the paper scene's APF plan, cached): they differ only
    # in the speed the reference plays it at and in the gains
    scene, path = planned("paper")
    system = System.build(params.model)
    out = []
    for label, speed, gains in TESTS:
        # the gain files are in loop units; the controller gets them times this plant's
        # output scale (1/K on the paper plant), so one gain set serves both model levels
        ctrl = controller_from_gains("anpid", gain_set(gains), system)
        # B's slower speed makes its reference FIG8_DURATION_RATIO times longer than A's:
        # the duration is an input of the figure, not something the loop decides
        traj = Trajectory.from_path(path, speed=speed)
        res = simulate(traj, ctrl, system, settle_time=params.settle_time)
        # the reference's own length; the run goes on for settle_time at the goal, the
        # last second of which the steady-state error is taken over
        out.append(Fig8Test(label, speed, gains, res, res.metrics(scene), float(traj.t[-1])))
    return Result(params, scene, path, out, float(system.output_scale))


def tables(res: Result) -> dict[str, dict[str, NDArray[np.float64]]]:
    """CSV columns of each test: reference, particle (mm) and gains (loop units) over time (s).

    Returns
    -------
    dict
        ``fig08_<label>`` → columns.
    """
    out = {}
    s = res.scale
    for t in res.tests:
        r = t.result
        out[f"fig08_{t.label}"] = {
            "t_s": r.t,
            "x_ref_mm": r.ref[:, 0, 0] * 1e3,
            "y_ref_mm": r.ref[:, 0, 1] * 1e3,
            "x_mm": r.pos[:, 0, 0] * 1e3,
            "y_mm": r.pos[:, 0, 1] * 1e3,
            **{f"{g}_{a}": r.gains[g][:, 0, k] / s for g in ("kp", "ki", "kd") for k, a in enumerate("xy")},
        }  # fmt: skip
    return out
