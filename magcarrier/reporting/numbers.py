"""Numbers as the report prints them: enough digits that what differs prints differently."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["distinct_digits", "span_text"]


def distinct_digits(values: Sequence[float], start: int) -> int:
    """The fewest significant digits (>= ``start``, <= 12) that print ``values`` apart.

    Parameters
    ----------
    values : sequence of float
        Numbers to be printed side by side (equal numbers may print the same).
    start : int
        Significant digits at least.

    Returns
    -------
    int

    Examples
    --------
    >>> distinct_digits([1.91, 1.94], 2)
    3
    """
    for d in range(start, 13):
        if len({f"{v:.{d}g}" for v in values}) == len(set(values)):
            return d
    return 12


def span_text(lo: float, hi: float, digits: int = 2, sep: str = "–") -> str:
    """``"lo–hi"`` with digits added until the bounds print apart (never ``"a–a"``).

    Parameters
    ----------
    lo, hi : float
        The interval's bounds, in the unit printed after them.
    digits : int
        Significant digits at least.
    sep : str
        Between the bounds.

    Returns
    -------
    str
        ``"a"`` followed by ", an interval of zero width" when ``lo == hi``.

    Examples
    --------
    >>> span_text(1.91, 1.94)
    '1.91–1.94'
    >>> span_text(2.0, 2.0)
    '2, an interval of zero width'
    """
    if lo == hi:
        return f"{lo:.{digits}g}, an interval of zero width"
    d = distinct_digits([lo, hi], digits)
    return f"{lo:.{d}g}{sep}{hi:.{d}g}"
