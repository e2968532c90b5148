"""Validation of parameters: one error type, one message format.

Every check raises :class:`ParameterError` (a ``ValueError``) whose message names
the parameter, the offending value and the valid range, e.g.
``"outer_radius = 0.005 is out of range: must be > inner_radius (0.01)"``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.exceptions import ParameterError

__all__ = [
    "ParameterError",
    "require",
    "require_finite",
    "require_finite_array",
    "require_in_range",
    "require_int",
    "require_points",
    "require_positive",
    "require_positive_array",
]


def require(condition: bool, name: str, value: Any, valid: str) -> None:
    """Raise :class:`ParameterError` unless ``condition`` holds."""
    if not condition:
        raise ParameterError(name, value, valid)


def require_finite(name: str, value: float) -> float:
    """Return ``float(value)``; raise unless it is a finite real number (not a bool: a
    ``true`` in a TOML or JSON file is a mistake, not 1)."""
    if isinstance(value, bool | np.bool_):
        raise ParameterError(name, value, "a finite real number (not a bool)")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "a finite real number") from None
    if not math.isfinite(x):
        raise ParameterError(name, value, "a finite real number")
    return x


def require_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``float(value)``; raise unless it is finite and > 0 (or >= 0)."""
    x = require_finite(name, value)
    if (x < 0) if allow_zero else (x <= 0):
        raise ParameterError(name, value, ">= 0" if allow_zero else "> 0")
    return x


def require_in_range(
    name: str,
    value: float,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> float:
    """Return ``float(value)``; raise unless ``lo <= value <= hi``.

    ``lo_open``/``hi_open`` make the bound strict. ``None`` means unbounded.
    """
    x = require_finite(name, value)
    bad_lo = lo is not None and (x <= lo if lo_open else x < lo)
    bad_hi = hi is not None and (x >= hi if hi_open else x > hi)
    if bad_lo or bad_hi:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise ParameterError(name, value, f"in {left}{lo_s}, {hi_s}{right}")
    return x


def require_int(name: str, value: Any, *, minimum: int = 1, maximum: int | None = None) -> int:
    """Return ``value`` as ``int``; raise unless it is an integer in range."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ParameterError(name, value, "an integer")
    if value < minimum or (maximum is not None and value > maximum):
        hi = "inf" if maximum is None else str(maximum)
        raise ParameterError(name, value, f"an integer in [{minimum}, {hi}]")
    return int(value)


def require_finite_array(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """Return ``value`` as a float64 array; raise if it holds NaN or inf."""
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, arr, "finite (no NaN or inf)")
    return arr


def require_positive_array(
    name: str, value: ArrayLike, *, allow_zero: bool = False, unit: str = ""
) -> NDArray[np.float64]:
    """Return ``value`` as a float64 array; raise unless every element is finite and > 0.

    Parameters
    ----------
    name : str
        Name of the parameter, as the caller spells it.
    value : array_like, any shape
        The values to check.
    allow_zero : bool
        Accept 0 (check ``>= 0`` instead of ``> 0``).
    unit : str
        Unit shown in the message after the bound (e.g. ``"s"``); empty for none.

    Returns
    -------
    ndarray of float64, shape of ``value``

    Raises
    ------
    ParameterError
        When an element is NaN, infinite or out of range.
    """
    arr = require_finite_array(name, value)
    ok = np.all(arr >= 0) if allow_zero else np.all(arr > 0)
    bound = ">= 0" if allow_zero else "> 0"
    require(bool(ok), name, arr, f"{bound} ({unit})" if unit else bound)
    return arr


def require_points(name: str, value: ArrayLike, dim: int = 3) -> NDArray[np.float64]:
    """Return points as a float64 array of shape ``(..., dim)``; raise otherwise."""
    arr = require_finite_array(name, value)
    if arr.ndim == 0 or arr.shape[-1] != dim:
        raise ParameterError(name, arr, f"an array of shape (..., {dim})")
    return arr
