"""Eq 24's non-linear terms scaled to a loop's errors: the share of each linear gain they add.

The NPID (Eq 24) adds to each linear gain ``k_i`` a term ``τ_i = v_i cosh(w_i e)``. Its
constants mean little until they are set against the errors the loop makes. With an error
scale ``e95`` (the 95th percentile of ``|e|`` of the linear loop, both axes, every run) and
a chosen argument ``x = w·e95``, the rule of :class:`TauScaling` is ``w_i = x/e95`` and
``v_i = s·k_i/cosh(x)``: at ``|e| = e95`` the τ term adds the share ``s`` to its linear gain,
at ``e = 0`` ``s/cosh(x)``, and ``s·cosh(w·e)/cosh(x)`` in between.

Examples
--------
>>> import numpy as np
>>> sc = TauScaling.of_errors(np.linspace(0, 1e-4, 101), {"kp": 1.0, "ki": 2.0, "kd": 0.1}, x=2.0)
>>> round(sc.e95 * 1e6, 3), round(sc.w)
(95.0, 21053)
>>> terms = sc.terms(0.5)
>>> round(float(terms["v1"] * np.cosh(sc.w * sc.e95)), 6)  # the share s of k_p at e95
0.5
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from magcarrier.validation import require, require_positive

__all__ = ["TauScaling"]


@dataclass(frozen=True)
class TauScaling:
    """Eq 24's weights from an error scale (module docstring).

    Parameters
    ----------
    e95 : float
        95th percentile of ``|e|``, m (> 0).
    median : float
        Median of ``|e|``, m (>= 0).
    x : float
        ``w·e95`` (> 0).
    gains : tuple of float
        The linear gains ``k_p, k_i, k_d`` (loop units).
    """

    e95: float
    median: float
    x: float
    gains: tuple[float, float, float]

    def __post_init__(self) -> None:
        require_positive("e95", self.e95)
        require_positive("median", self.median, allow_zero=True)
        require_positive("x", self.x)
        require(len(self.gains) == 3, "gains", self.gains, "(k_p, k_i, k_d)")

    @classmethod
    def of_errors(cls, errors: ArrayLike, gains: Mapping[str, Any], x: float) -> TauScaling:
        """The scaling of a linear loop's tracking errors.

        Parameters
        ----------
        errors : array_like
            Tracking errors, m (any shape; both axes, every run).
        gains : mapping
            ``kp``, ``ki``, ``kd`` (loop units).
        x : float
            ``w·e95``.

        Returns
        -------
        TauScaling
        """
        e = np.abs(np.asarray(errors, dtype=float)).ravel()
        e95, med = float(np.percentile(e, 95)), float(np.median(e))
        return cls(e95, med, x, (gains["kp"], gains["ki"], gains["kd"]))

    @property
    def w(self) -> float:
        """The weight ``w_i = x/e95`` of every gain, 1/m."""
        return self.x / self.e95

    def terms(self, share: float) -> dict[str, float]:
        """``w1..3`` and ``v1..3`` that add ``share`` of each linear gain at ``e95``.

        Parameters
        ----------
        share : float
            ``s`` (> 0).

        Returns
        -------
        dict of str to float
            Loop units, as a gain file holds them.
        """
        lin = dict(zip("123", self.gains, strict=True))
        return {
            **{f"w{i}": self.w for i in lin},
            **{f"v{i}": share * lin[i] / np.cosh(self.x) for i in lin},
        }

    def summary(self, share: float) -> dict[str, Any]:
        """The scaling at ``share`` in a report's units.

        Parameters
        ----------
        share : float

        Returns
        -------
        dict
            ``e95_um``, ``median_um``, ``w_per_m``, ``v_loop`` (``v1..3``) and the share of
            each gain the τ term adds at e = 0, the median ``|e|`` and ``e95``
            (``share_at_0``, ``share_at_median``, ``share_at_e95``).
        """
        t = self.terms(share)
        return {
            "e95_um": self.e95 * 1e6,
            "median_um": self.median * 1e6,
            "w_per_m": self.w,
            "v_loop": {f"v{i}": t[f"v{i}"] for i in "123"},
            "share_at_0": share / np.cosh(self.x),
            "share_at_median": share * np.cosh(self.w * self.median) / np.cosh(self.x),
            "share_at_e95": share,
        }
