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
* The physically consistent value carried through the model is Eq 8's own
  ``|∂B̃²/∂x|`` at 15 mm, ``B_CONSTANT_SI`` (μr = 100, as the paper).
"""

from __future__ import annotations

from typing import Literal

__all__ = [
    "B_CONSTANT_PAPER",
    "B_CONSTANT_PAPER_UNIT_SI",
    "B_CONSTANT_SI",
    "B_DISTANCE",
    "COIL_RESISTANCE",
    "EQ9_COEFFS_PAPER",
    "EQ9_UNIT_SI",
    "FIG3_CURRENT",
    "MAX_CURRENT",
    "RESERVOIR_SIZE",
    "REYNOLDS_BOUND",
    "ROI_SIZE",
    "SPEED_BOUND",
    "b_constant",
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


def eq9_paper(x: float) -> float:
    """Eq 9 as printed, converted to SI: ``x`` in m, returns T²/m."""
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
