"""Fig 8: simulated tracking of the planned path with the A-NPID on the paper's plant.

Three tests on the paper scene's APF path, A-NPID on the paper's plant model (Eq 28), no
disturbances (the paper's simulation): A/D hand gains at 1 mm/s, B/E the same gains at
250 µm/s (the path played :data:`magcarrier.paper.FIG8_DURATION_RATIO` times slower),
C/F gains tuned by differential evolution (``data/gains/anpid_tuned.json``) at 1 mm/s.

:func:`run` → :class:`Result`; :func:`section` gives the report rows (ISE beside
:data:`magcarrier.paper.FIG8_PAPER_ISE`, SSE, deviations, the ISE ratio B/A) and notes,
:func:`tables` the CSV columns and :func:`figures` the tracking and gain figures.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from magcarrier import paper
from magcarrier.control.metrics import Metrics
from magcarrier.control.simulator import SimResult, System, simulate
from magcarrier.control.tuning import controller_from_gains
from magcarrier.experiments._common import gain_set, planned
from magcarrier.reporting.report import Row
from magcarrier.validation import require

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["TESTS", "Fig8Test", "Params", "Result", "figures", "run", "section", "tables"]

TESTS = (("A", 1e-3, "hand"), ("B", 250e-6, "hand"), ("C", 1e-3, "tuned"))
"""``(label, speed m/s, gain set)`` of the three tests."""

_NOTE = {
    "A": "hand gains chosen by us (the paper's are not given); x matches by construction of the gains, not a prediction",
    "B": "same gains, slower reference: a fixed-gain loop's ISE scales as speed² x duration",
    "C": "DE-tuned (paper: COVID-19 optimiser, not implemented); limited by the 30 fps / 1-frame-latency loop",
}
_PAPER_SSE = {"A": "not satisfying (A)", "B": "less than A", "C": "small (C)"}
_PAPER_DEV = {
    "A": "large (tracking not satisfying)",
    "B": "smaller than A",
    "C": "no significant deviation",
}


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
        require(self.model in ("paper", "full"), "model", self.model, "'paper' or 'full'")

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
    scene, path = planned("paper")
    system = System.build(params.model)
    out = []
    for label, speed, gains in TESTS:
        ctrl = controller_from_gains("anpid", gain_set(gains), system)
        traj = Trajectory.from_path(path, speed=speed)
        res = simulate(traj, ctrl, system, settle_time=params.settle_time)
        out.append(Fig8Test(label, speed, gains, res, res.metrics(scene), float(traj.t[-1])))
    return Result(params, scene, path, out, float(system.output_scale))


def _check(res: Result) -> None:
    labels = tuple(t.label for t in res.tests)
    require(labels == ("A", "B", "C"), "tests", labels, "the three tests ('A', 'B', 'C') of run()")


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


def _gain_motion(res: Result, t: Fig8Test) -> str:
    """``"k_p +a…+b %, k_i …"``: the gains' range over the run relative to their start."""
    parts = []
    for g in ("kp", "ki", "kd"):
        a = t.result.gains[g][:, 0, :]
        a0 = a[0]
        if np.any(a0 == 0):
            continue
        rel = (a / a0 - 1.0) * 100
        parts.append(f"{g} {_pct(rel.min())} to {_pct(rel.max())} %")
    return ", ".join(parts)


def _pct(x: float) -> str:
    """A signed percentage: 2 significant digits, whole from 100 up, ``+0`` below 0.01."""
    if abs(x) < 0.01:
        return "+0"
    return f"{x:+.0f}" if abs(x) >= 100 else f"{x:+.2g}"


def _notes(res: Result) -> str:
    a, b, c = res.tests
    ia, ib, ic = (t.metrics.ise[0] * 1e6 for t in res.tests)
    pa, pb, pc = (np.array(paper.FIG8_PAPER_ISE[k]) for k in "ABC")
    speed_ratio = a.speed / b.speed
    ratio = ib / ia
    p_ratio = pb / pa
    dev = {t.label: t.metrics.summary()["max_dev_um"] for t in res.tests}
    order = (
        "A > B > C"
        if dev["A"] > dev["B"] > dev["C"]
        else " / ".join(f"{k} {v:.3g} µm" for k, v in dev.items())
    )
    return f"""Plant: Eq 28 with K = a·b/c (b = the paper's 0.28×10⁵ read as mT²/mm = 28 T²/m), T = m/c, integrated exactly per
1/120 s sub-step; controller output = current (the paper's reading), at 30 frames/s with one frame of latency. Gains are
in loop units (k_p in 1/s) × 1/K. Eq 24's τ terms are scaled by v = 0.01 loop units (see `magcarrier.control.controllers`).
The paper's hand gains are not published: our A/B ISEs depend on our choice; C is the honest comparison (tuned by DE on
the same objective): ISE x, y = {ic[0]:.2g}, {ic[1]:.2g} mm²·s against the paper's {pc[0]:g}, {pc[1]:g}.

Test B plays the path {speed_ratio:g}x slower than A ({a.ref_duration:.1f} s and {b.ref_duration:.1f} s of reference, an input of the
figure). The largest deviation from the reference orders {order} (the paper: A large, B smaller, C none). ISE B/A
is {ratio[0]:.2f} (x) and {ratio[1]:.2f} (y); a fixed-gain linear loop lags a reference moving at v by ∝ v for a time ∝ 1/v,
so its ISE ∝ v, i.e. {1 / speed_ratio:.2f} here; the paper's B/A is {p_ratio[0]:.2f} / {p_ratio[1]:.2f}, which a loop whose error shrinks
with the speed does not give. Over test A the A-NPID's gains (paper's MIT rule, `fig08_gains_A.png`) move by
{_gain_motion(res, a)} of their start; over C by {_gain_motion(res, c)} (`fig08_gains_C.png`)."""


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 8.

    Returns
    -------
    rows : list of Row
        ISE x and y (mm²·s) beside the paper's, SSE and maximum deviation (µm) per test,
        and the ISE ratio B/A beside the paper's.
    notes : str
        Markdown notes, every number from ``res``.

    Raises
    ------
    ParameterError
        When the tests are not A, B, C.
    """
    _check(res)
    rows = []
    settle = res.params.settle_time
    for t in res.tests:
        s = t.metrics.summary()
        px, py = paper.FIG8_PAPER_ISE[t.label]
        d = "DEF"["ABC".index(t.label)]
        rows += [
            Row(f"Fig 8{d}", f"ISE x, test {t.label}", px, s["ise_x_mm2s"], "mm²·s", _NOTE[t.label]),
            Row(f"Fig 8{d}", f"ISE y, test {t.label}", py, s["ise_y_mm2s"], "mm²·s", ""),
            Row(f"Fig 8{t.label}", f"steady-state error, test {t.label}", _PAPER_SSE[t.label],
                s["sse_um"], "µm", f"mean distance to the goal over the last 1 s of {settle:g} s held at the goal"),
            Row(f"Fig 8{t.label}", f"max deviation from the reference, test {t.label}", _PAPER_DEV[t.label],
                s["max_dev_um"], "µm", "largest distance between particle and reference over the run"),
        ]  # fmt: skip
    a, b, _ = res.tests
    pa, pb = (np.array(paper.FIG8_PAPER_ISE[k]) for k in "AB")
    p_ratio = pb / pa
    ratio = b.metrics.ise[0] / a.metrics.ise[0]
    rows.append(
        Row("Fig 8E", "ISE test B / test A (x, y)", f"{p_ratio[0]:.2f} / {p_ratio[1]:.2f}",
            f"{ratio[0]:.2f} / {ratio[1]:.2f}", "",
            f"a fixed-gain linear loop: ISE ∝ speed, i.e. {b.speed / a.speed:.2f}")
    )  # fmt: skip
    return rows, _notes(res)


def figures(res: Result) -> dict[str, Figure]:
    """``fig08_tracking`` (tracking and x/y against time) and ``fig08_gains_<label>`` (the
    A-NPID's gains over each test)."""
    from magcarrier.plotting.gains import plot_gains
    from magcarrier.plotting.tracking_sim import plot_fig08_tracking

    out = {"fig08_tracking": plot_fig08_tracking(res.scene, res.tests, paper.FIG8_PAPER_ISE)}
    for t in res.tests:
        title = f"A-NPID gains, test {t.label} ({t.gains} gains, {t.speed * 1e6:.0f} µm/s)"
        out[f"fig08_gains_{t.label}"] = plot_gains(t.result, res.scale, title=title)
    return out
