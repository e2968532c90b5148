"""Summary of a sweep's run table: success rate and error per controller and axis value.

A run *succeeds* when it reached the goal without collision and the run monitor did
not stop it (``outcome == "ok"``). For every controller and every value of every
varied axis (scene, speed and the disturbance axes with more than one value; the other
axes marginalised, i.e. pooled), :func:`summarize` gives the number of runs, the
success rate with its 95 % Wilson score interval, and the mean of the error metrics
with a 95 % Student-t interval (:func:`scipy.stats.t`), over the runs that were not
stopped (``outcome == "ok"``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from magcarrier.sweep.spec import AXES, SweepSpec

__all__ = [
    "ERROR_METRICS",
    "StokesRange",
    "mean_ci",
    "stokes_range",
    "success",
    "summarize",
    "varied_axes",
    "wilson",
]

ERROR_METRICS = ("ise_mm2s", "max_dev_um", "sse_um")
"""Error columns summarised (``ise_mm2s`` = ISE x + ISE y)."""


@dataclass(frozen=True)
class StokesRange:
    """Where a run table's runs stand against Stokes drag's range (column ``reynolds_max``).

    Attributes
    ----------
    runs : int
        Rows of the table that record the number.
    over : int
        Rows whose peak Reynolds number (Eq 11) passed
        :data:`magcarrier.physics.particle.STOKES_RE_MAX`.
    over_stopped : int
        Of those, the rows the run monitor stopped (``outcome != "ok"``).
    peak : float
        Largest ``reynolds_max`` of the table (dimensionless).
    """

    runs: int
    over: int
    over_stopped: int
    peak: float


def stokes_range(table: pd.DataFrame) -> StokesRange | None:
    """How many runs of ``table`` left Stokes drag's range; None when the table has no
    ``reynolds_max`` column, or no row with a finite one (a table, or the rows of chunks,
    written before it was recorded: those rows are not counted).

    Parameters
    ----------
    table : pandas.DataFrame
        A run table with ``reynolds_max`` and, optionally, ``outcome``.

    Returns
    -------
    StokesRange or None
    """
    from magcarrier.physics.particle import STOKES_RE_MAX

    if "reynolds_max" not in table.columns:
        return None
    re_max = table["reynolds_max"].to_numpy(dtype=float)
    known = np.isfinite(re_max)  # rows of chunks written before the column: NaN
    if not known.any():
        return None
    over = known & (re_max > STOKES_RE_MAX)
    stopped = (
        table["outcome"].to_numpy() != "ok" if "outcome" in table.columns else np.zeros_like(over)
    )
    return StokesRange(
        runs=int(known.sum()),
        over=int(over.sum()),
        over_stopped=int((over & stopped).sum()),
        peak=float(re_max[known].max()),
    )


def wilson(k: np.ndarray | int, n: np.ndarray | int, z: float = 1.959963984540054):
    """95 % Wilson score interval ``(lo, hi)`` of a proportion ``k/n`` (NaN for n = 0)."""
    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        den = 1 + z**2 / n
        mid = (p + z**2 / (2 * n)) / den
        half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / den
    return mid - half, mid + half


def mean_ci(x: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """Mean and its Student-t confidence interval ``(mean, lo, hi)`` (NaN for < 2 finite)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return np.nan, np.nan, np.nan
    m = float(x.mean())
    if x.size < 2:
        return m, np.nan, np.nan
    half = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))
    return m, m - half, m + half


def success(table: pd.DataFrame) -> pd.Series:
    """Per run: reached, not collided, not stopped."""
    ok = table["outcome"] == "ok" if "outcome" in table else True
    return table["reached"].astype(bool) & ~table["collided"].astype(bool) & ok


def varied_axes(table: pd.DataFrame, spec: SweepSpec | None = None) -> list[str]:
    """Columns that take more than one value: scene, speed and disturbance axes."""
    cand = ["scene", "speed_m_s", *AXES]
    return [c for c in cand if c in table and table[c].nunique() > 1]


def summarize(table: pd.DataFrame, spec: SweepSpec | None = None) -> pd.DataFrame:
    """One row per controller × varied axis × value (see the module docstring).

    Columns: ``controller, axis, value, n, success_rate, success_lo, success_hi`` and,
    for each of :data:`ERROR_METRICS`, ``<m>_mean, <m>_lo, <m>_hi``. With no varied
    axis, one row per controller with ``axis = "all"``.
    """
    t = table.copy()
    t["success"] = success(t)
    if "ise_x_mm2s" in t and "ise_y_mm2s" in t:
        t["ise_mm2s"] = t["ise_x_mm2s"] + t["ise_y_mm2s"]
    axes = varied_axes(t, spec) or ["all"]
    if axes == ["all"]:
        t["all"] = "all"
    oat = spec is not None and spec.design == "one_at_a_time"
    rows = []
    for ctrl, g in t.groupby("controller", sort=False):
        for axis in axes:
            if oat and axis in spec.axes:  # the other axes at their nominal (first) value
                keep = np.ones(len(g), dtype=bool)
                for other, values in spec.axes.items():
                    if other != axis:
                        keep &= (g[other] == values[0]).to_numpy()
                g_axis = g[keep]
            else:
                g_axis = g
            for value, h in g_axis.groupby(axis, sort=True):
                n = len(h)
                k = int(h["success"].sum())
                lo, hi = wilson(k, n)
                row = {
                    "controller": ctrl,
                    "axis": axis,
                    "value": str(value),
                    "n": n,
                    "success_rate": k / n,
                    "success_lo": float(lo),
                    "success_hi": float(hi),
                }
                live = h[h["outcome"] == "ok"] if "outcome" in h else h
                for m in ERROR_METRICS:
                    if m in live:
                        row[f"{m}_mean"], row[f"{m}_lo"], row[f"{m}_hi"] = mean_ci(live[m])
                rows.append(row)
    out = pd.DataFrame(rows)
    out["value"] = out["value"].astype(str)
    return out
