"""The paper's numbers in one place (SI where they have units).

Units puzzle of Eq 9 and of ``b`` (§2.2, §2.5), resolved in this package:

* Eq 9, ``f(x) = −17.15x³ + 1264x² − 31360x + 267100``, has no stated units. With
  ``B̃`` in mT per ampere and ``x`` in mm it is of the order of Eq 8's
  ``|∂B̃²/∂x|`` in mT²/mm (Eq 8 at μr = 100: 1.88×10⁴ at 15 mm; the polynomial
  2.32×10⁴). It is positive while ``B̃²`` falls away from the coil, so it is the
  magnitude (the derivative with ``x`` measured toward the coil, i.e. along the
  force). So Eq 9 is in **mT²/mm** with x in mm; 1 mT²/mm = 10⁻³ T²/m.
* ``b = 0.28×10⁵ mT²/m`` "at x = 15 mm": read literally (0.028 T²/m) it is a
  thousandth of both Eq 8 and Eq 9; read in mT²/mm (as Eq 9) it is 28 T²/m, the
  same order as Eq 9 at 15 mm (23.2 T²/m) and Eq 8 (18.8 T²/m). We take the
  mT²/mm reading: ``b_constant("paper") = 28 T²/m``.
* Both values are selectable wherever ``b`` is used (:func:`b_value`: ``"paper"`` or
  ``"eq8"``/``"si"``, or a number). The **reproduction default** is the paper's 28 T²/m
  (every plant and the allocation unless told otherwise); Eq 8's own ``|∂B̃²/∂x|`` at
  15 mm, ``B_CONSTANT_SI`` = 18.8 T²/m (μr = 100, as the paper), is the physically
  consistent alternative. 28 T²/m is close to the mean of Eq 9 over x = 10–20 mm
  (:func:`eq9_mean`, 27.3 T²/m): the paper's b is probably that average.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:  # pragma: no cover - annotations only: this module imports nothing at run time
    import numpy as np
    from numpy.typing import NDArray

__all__ = [
    "B_CONSTANT_PAPER",
    "B_CONSTANT_PAPER_UNIT_SI",
    "B_CONSTANT_SI",
    "B_DEFAULT",
    "B_DISTANCE",
    "COIL_RESISTANCE",
    "EQ9_COEFFS_PAPER",
    "EQ9_UNIT_SI",
    "FIG3_CURRENT",
    "MAX_CURRENT",
    "PAPER_SPEEDS",
    "RESERVOIR_SIZE",
    "REYNOLDS_BOUND",
    "ROI_SIZE",
    "SPEED_BOUND",
    "b_constant",
    "b_label",
    "b_value",
    "eq9_mean",
    "eq9_paper",
]

EQ9_COEFFS_PAPER = (-17.15, 1264.0, -31360.0, 267100.0)
"""Eq 9 coefficients, highest power first, as printed (mT²/mm with x in mm)."""

EQ9_UNIT_SI = 1e-3
"""Size of Eq 9's unit (mT²/mm) in T²/m."""

B_CONSTANT_PAPER = 0.28e5
"""``b`` as printed in §2.5 (labelled "mT²/m"; we read it as mT²/mm)."""

B_CONSTANT_PAPER_UNIT_SI = 1e-3
"""Size of the unit we read ``b`` in (mT²/mm) in T²/m."""

B_CONSTANT_SI = 18.796858900493874
"""``|∂B̃²/∂x|`` of Eq 8 at 15 mm, 1 A, μr = 100 (T²/m); checked against the model."""

B_DISTANCE = 15e-3
"""Distance from the coil face at which the paper evaluates ``b`` (m)."""

FIG3_CURRENT = 0.8
"""Current of Fig 3 (A)."""

MAX_CURRENT = 2.0
"""Maximum driver current, L298N (A)."""

COIL_RESISTANCE = 6.0
"""Measured series resistance of one coil (Ω)."""

RESERVOIR_SIZE = 10e-3
"""Side of the square reservoir (m)."""

ROI_SIZE = 3e-3
"""Side of the region of interest under the microscope (m)."""

SPEED_BOUND = 1e-3
"""Speed the paper assumes is never exceeded (m/s), §2.2."""

REYNOLDS_BOUND = 0.1
"""Reynolds number the paper quotes for that speed, §2.2."""

PAPER_SPEEDS: dict[str, float] = {
    "sim_fast": 1e-3,
    "sim_slow": 250e-6,
    "exp_1": 58e-6,
    "exp_2": 44e-6,
    "exp_3": 35e-6,
}
"""Average speeds used in the paper (m/s): simulation (Fig 8A, 8B), experiment (Fig 13A–C)."""


def eq9_paper(x: float | NDArray[np.float64]) -> float | NDArray[np.float64]:
    """Eq 9 as printed, converted to SI: ``x`` in m (scalar or array), returns T²/m."""
    xm = x * 1e3
    c3, c2, c1, c0 = EQ9_COEFFS_PAPER
    return (((c3 * xm + c2) * xm + c1) * xm + c0) * EQ9_UNIT_SI


def b_constant(kind: Literal["si", "paper"] = "si") -> float:
    """The constant ``b`` of Eq 27 (T²/(m·A²)).

    Parameters
    ----------
    kind : {"si", "paper"}
        ``"si"``: Eq 8's ``|∂B̃²/∂x|`` at 15 mm (physically consistent, μr = 100);
        ``"paper"``: the printed 0.28×10⁵ read as mT²/mm (= 28 T²/m).

    Returns
    -------
    float
        ``b`` in T²/m per A².
    """
    if kind == "si":
        return B_CONSTANT_SI
    if kind == "paper":
        return B_CONSTANT_PAPER * B_CONSTANT_PAPER_UNIT_SI
    from magcarrier.validation import ParameterError

    raise ParameterError("kind", kind, "'si' or 'paper'")


B_DEFAULT = "paper"
"""Which ``b`` the reproduction uses when none is given (:func:`b_value`): the paper's."""

_B_NAMES = {"paper": "paper", "si": "si", "eq8": "si"}


def b_value(b: float | str | None = None) -> float:
    """Resolve a ``b`` given by name or value to T²/m (per A²).

    Parameters
    ----------
    b : float or {"paper", "eq8", "si"} or None
        A value in T²/m (> 0, finite); ``"paper"``: the printed 0.28×10⁵ read as mT²/mm
        (28 T²/m); ``"eq8"`` (alias ``"si"``): Eq 8 at 15 mm, 18.8 T²/m; None:
        :data:`B_DEFAULT`.

    Returns
    -------
    float
        ``b`` in T²/m.

    Raises
    ------
    ParameterError
        On an unknown name or a non-positive value.
    """
    from magcarrier.validation import ParameterError, require_positive

    if b is None:
        b = B_DEFAULT
    if isinstance(b, str):
        if b not in _B_NAMES:
            raise ParameterError("b", b, "'paper', 'eq8' (or 'si') or a value in T²/m")
        return b_constant(_B_NAMES[b])  # type: ignore[arg-type]
    return require_positive("b", b)


def b_label(b: float | str | None = None) -> str:
    """Report wording of the ``b`` a run used, e.g. ``"b = 28.0 T²/m (the paper's)"``.

    Parameters
    ----------
    b : float or str or None
        As for :func:`b_value`.

    Returns
    -------
    str
        The value (T²/m, 3 significant digits) and, when it is one of the two named
        values, which.
    """
    v = b_value(b)
    if abs(v - b_constant("paper")) < 1e-12:
        which = " (the paper's 0.28×10⁵ read as mT²/mm)"
    elif abs(v - b_constant("si")) < 1e-12:
        which = " (Eq 8 at 15 mm)"
    else:
        which = ""
    return f"b = {v:.3g} T²/m{which}"


def eq9_mean(x0: float = 10e-3, x1: float = 20e-3) -> float:
    """Mean of Eq 9 as printed over ``[x0, x1]`` (m), T²/m: the polynomial's exact integral
    divided by the interval (10–20 mm: 27.3 T²/m, close to the paper's b = 28 T²/m)."""
    from magcarrier.validation import require

    require(0 <= x0 < x1, "x1", x1, f"> x0 ({x0}) >= 0 (m)")
    c3, c2, c1, c0 = EQ9_COEFFS_PAPER
    a, b = x0 * 1e3, x1 * 1e3

    def prim(x: float) -> float:
        return ((c3 / 4 * x + c2 / 3) * x + c1 / 2) * x * x + c0 * x

    return (prim(b) - prim(a)) / (b - a) * EQ9_UNIT_SI


# -- control results the paper prints (Fig 8, 13, 15; §3) ------------------------------

FIG8_PAPER_ISE = {"A": (0.21, 0.31), "B": (0.28, 0.21), "C": (4e-4, 4e-4)}
"""Fig 8D-F: ISE per simulation test (x, y), mm²·s."""

FIG8_DURATION_RATIO = 4.0
"""§3.1: test B plays the test-A path four times slower (an input of Fig 8, not a result)."""

EXPERIMENT_SPEEDS = (35e-6, 44e-6, 58e-6)
"""Average speeds of the paper's rig experiments (Fig 13, Fig 15), m/s."""

FIG13_PAPER_ISE = {58e-6: (0.43, 0.56), 44e-6: (0.53, 0.40), 35e-6: (0.15, 0.19)}
"""Fig 13D-F: ISE (x, y) of the rig experiments by average speed (m/s), mm²·s."""

FIG15_PAPER_SSE_UM = {"anpid": 4.0, "pid": 150.0}
"""Fig 15 / §3.2: steady-state error near the wall, µm (A-NPID ≈ 4, PID ≈ 150 "in the best case")."""

__all__ += [
    "EXPERIMENT_SPEEDS",
    "FIG8_DURATION_RATIO",
    "FIG8_PAPER_ISE",
    "FIG13_PAPER_ISE",
    "FIG15_PAPER_SSE_UM",
]
