"""Fig 8: simulated tracking with the A-NPID — tables and report rows.

The experiment is :func:`magcarrier.experiments.control_runs.fig8`; :func:`tables` gives
the CSV columns of each test and :func:`section` the report rows (ISE beside
:data:`magcarrier.experiments.control_runs.FIG8_PAPER_ISE`, SSE, deviations, ratios)
and notes of the ``05_tracking_sim`` notebook.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from magcarrier.experiments.control_runs import FIG8_PAPER_ISE, Fig8Test
from magcarrier.reporting.report import Row
from magcarrier.validation import require, require_positive

__all__ = ["NOTES", "PAPER_DURATION_RATIO", "section", "tables"]

PAPER_DURATION_RATIO = 4
"""§3.1: test B plays the same path four times slower than test A."""

PAPER_ISE_RATIO_BA = "1.33 / 0.68"
"""Fig 8E over 8D: the paper's ISE of test B over test A (x / y)."""

_NOTE = {
    "A": "hand gains chosen by us (the paper's are not given); x matches by construction of the gains, not a prediction",
    "B": "same gains, 4x slower: our ISE scales as speed² x duration (÷4); the paper's stays ~equal",
    "C": "DE-tuned (paper: COVID-19 optimiser, not implemented); limited by the 30 fps / 1-frame-latency loop",
}
_PAPER_SSE = {"A": "not satisfying (A)", "B": "less than A", "C": "small (C)"}
_PAPER_DEV = {
    "A": "large (tracking not satisfying)",
    "B": "smaller than A",
    "C": "no significant deviation",
}

NOTES = """Plant: Eq 28 with K = a·b/c (b = the paper's 0.28×10⁵ read as mT²/mm = 28 T²/m, so K ≈ 1.8 m/s per A)
and T = m/c ≈ 0.8 ms, integrated exactly per 1/120 s sub-step; controller output = current (the paper's reading).
The plant is very fast compared with the 30 fps camera: what limits tracking is the frame rate and the one-frame
latency (k_p·dt < 1), not the particle's inertia. Gains are in loop units (k_p in 1/s) × 1/K.
Eq 24 taken literally (τ = cosh(w·e) ≥ 1 added to every gain) would add 1 A·s/m to k_d and destabilise the loop in
SI units, so the τ terms are scaled by v = 0.01 loop units (see `magcarrier.control.controllers`).
The paper's hand gains are not published: our A/B ISEs depend entirely on our choice; C is the honest comparison
(tuned by DE on the same objective, ISE ≈ 10⁻⁴ mm²·s, the paper's ≈ 4×10⁻⁴).
Qualitatively the three tests match the paper's description: A (hand gains, 1 mm/s) lags visibly and cuts the bends,
B (same gains, 4x slower reference) follows much closer, C (tuned) tracks almost perfectly (max deviations in the rows).
What does not match is the ISE of B: the paper's stays about equal to A's (0.28/0.21 vs 0.21/0.31) although the test is
4x longer; a linear loop with fixed gains gives ISE ∝ speed (lag ∝ v, duration ∝ 1/v), so ours is ÷4. The paper's
B would need an error that does not shrink with the speed (e.g. a noise- or disturbance-dominated error), which its
simulation does not describe. Test A/B use the paper's (un-normalised) MIT rule; `ANPID(adaptation="normalized")`
is used in Fig 15 only, where the plain rule fails near the wall."""


def _check_tests(tests: Sequence[Fig8Test]) -> None:
    labels = tuple(t.label for t in tests)
    require(labels == ("A", "B", "C"), "tests", labels, "the three tests ('A', 'B', 'C') of fig8")


def tables(tests: Sequence[Fig8Test], scale: float) -> dict[str, dict[str, NDArray[np.float64]]]:
    """CSV columns of each test: reference, particle (mm) and gains (loop units) over time (s).

    Parameters
    ----------
    tests : sequence of Fig8Test
        The tests of :func:`~magcarrier.experiments.control_runs.fig8`.
    scale : float
        The system's output scale (``System.build(model).output_scale``, A per loop
        unit, > 0): gains are divided by it.

    Returns
    -------
    dict
        ``fig08_<label>`` → columns.

    Raises
    ------
    ParameterError
        When ``scale`` is not positive.
    """
    require_positive("scale", scale)
    out = {}
    for t in tests:
        r = t.result
        out[f"fig08_{t.label}"] = {
            "t_s": r.t,
            "x_ref_mm": r.ref[:, 0, 0] * 1e3,
            "y_ref_mm": r.ref[:, 0, 1] * 1e3,
            "x_mm": r.pos[:, 0, 0] * 1e3,
            "y_mm": r.pos[:, 0, 1] * 1e3,
            "kp_x": r.gains["kp"][:, 0, 0] / scale,
            "ki_x": r.gains["ki"][:, 0, 0] / scale,
            "kd_x": r.gains["kd"][:, 0, 0] / scale,
        }
    return out


def section(tests: Sequence[Fig8Test]) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 8.

    Parameters
    ----------
    tests : sequence of Fig8Test
        Tests A, B, C of :func:`~magcarrier.experiments.control_runs.fig8`, in that order.

    Returns
    -------
    rows : list of Row
        ISE x and y (mm²·s) beside the paper's, SSE and maximum deviation (µm) per
        test, the duration ratio B/A (paper: 4) and the ISE ratio B/A.
    notes : str
        Markdown notes.

    Raises
    ------
    ParameterError
        When the tests are not A, B, C.
    """
    _check_tests(tests)
    rows = []
    for t in tests:
        s = t.metrics.summary()
        px, py = FIG8_PAPER_ISE[t.label]
        d = "DEF"["ABC".index(t.label)]
        rows += [
            Row(f"Fig 8{d}", f"ISE x, test {t.label}", px, s["ise_x_mm2s"], "mm²·s", _NOTE[t.label]),
            Row(f"Fig 8{d}", f"ISE y, test {t.label}", py, s["ise_y_mm2s"], "mm²·s", ""),
            Row(f"Fig 8{t.label}", f"steady-state error, test {t.label}", _PAPER_SSE[t.label],
                s["sse_um"], "µm", "mean distance to the goal over the last 1 s of 3 s held at the goal"),
        ]  # fmt: skip
    a, b, _ = tests
    rows += [
        Row("§3.1", "reference duration, test B / test A", PAPER_DURATION_RATIO, b.ref_duration / a.ref_duration, "",
            f"{a.ref_duration:.2f} s and {b.ref_duration:.2f} s of reference (the same path played 4x slower), each followed by 3 s at the goal"),
        *(Row(f"Fig 8{t.label}", f"max deviation from the reference, test {t.label}", _PAPER_DEV[t.label],
              t.metrics.summary()["max_dev_um"], "µm", "largest distance between particle and reference over the run")
          for t in tests),
        Row("Fig 8E", "ISE test B / test A (x, y)", PAPER_ISE_RATIO_BA, f"{b.metrics.ise[0, 0] / a.metrics.ise[0, 0]:.2f} / {b.metrics.ise[0, 1] / a.metrics.ise[0, 1]:.2f}", "",
            "a fixed-gain linear loop lags a reference moving at v by ∝ v over a time ∝ 1/v: ISE ∝ v, i.e. ÷4 (closed form 0.25)"),
    ]  # fmt: skip
    return rows, NOTES
