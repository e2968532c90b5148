"""Robustness study: success rate and tracking error over a Monte-Carlo sweep, per controller.

The sweep (:mod:`magcarrier.sweep`) runs a TOML spec (default ``data/sweeps/small.toml``:
PID and A-NPID with their tuned gains and the MPC (:mod:`magcarrier.control.mpc`) with
its defaults, on the full four-coil model, one axis at a time around a nominal:
meniscus strength, measurement noise, camera latency, core-factor mismatch; 20 seeds
per cell) on dask.distributed; this module turns its run table into the statistics:
success rates with 95 % Wilson intervals and mean errors with 95 % t intervals against
each varied axis, per controller (:func:`nominal_stats`, :func:`lowest_success` and the
sweep's summary), and for an MPC the paired difference of its ISE and SSE from each
other controller's at the nominal (:func:`paired_difference`: runs matched on scene,
speed and seed).

:func:`run` (``Params`` → :class:`Result`) and :func:`tables`;
:mod:`magcarrier.reporting.sections.robustness` writes the report, every number in its
notes read from the table.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from magcarrier.resources import source_root
from magcarrier.sweep import SweepSpec, load_spec, run_sweep, summarize
from magcarrier.sweep.spec import find_spec
from magcarrier.sweep.summary import success
from magcarrier.validation import require

__all__ = [
    "MIN_SEEDS",
    "Params",
    "Result",
    "lowest_success",
    "mpc_names",
    "nominal",
    "nominal_stats",
    "paired_difference",
    "run",
    "run_table",
    "tables",
]


@dataclass(frozen=True)
class Params:
    """Inputs of the robustness study.

    Parameters
    ----------
    spec : str or Path
        Sweep spec file or shipped name (``"small"``, ``"example"``, ``"quick"``).
    quick : bool
        Test mode: the tiny ``"quick"`` spec, run in process (seconds).
    store : str or Path
        Folder of the sweep's chunks and run table ``runs.parquet`` (relative: from the
        repository root).
    fresh : bool
        Delete ``store`` first (recompute every chunk); False resumes a partial sweep.
    scheduler : str or None
        None: a LocalCluster; ``"serial"``: in process; else a scheduler address.
    """

    spec: str | Path = "small"
    quick: bool = False
    store: str | Path = "build/sweeps/robustness"
    fresh: bool = True
    scheduler: str | None = None

    @property
    def spec_used(self) -> str | Path:
        """The spec run: ``"quick"`` in quick mode, else :attr:`spec`."""
        return "quick" if self.quick else self.spec

    @property
    def scheduler_used(self) -> str | None:
        """``"serial"`` in quick mode, else :attr:`scheduler`."""
        return "serial" if self.quick else self.scheduler

    def __post_init__(self) -> None:
        require(str(self.spec) != "", "spec", self.spec, "a spec file or name")
        require(str(self.store) != "", "store", self.store, "a folder")


@dataclass(frozen=True, eq=False)
class Result:
    """The sweep's spec, run table (one row per run) and summary."""

    spec: SweepSpec
    table: pd.DataFrame
    summary: pd.DataFrame
    wall_s: float
    store: Path
    scheduler: str | None = None


def run(params: Params) -> Result:
    """Run (or resume) the sweep and summarise it."""
    spec = load_spec(find_spec(params.spec_used))
    store = Path(params.store)
    if not store.is_absolute():
        store = (source_root() or Path.cwd()) / store
    if params.fresh and store.exists():
        shutil.rmtree(store)
    res = run_sweep(spec, store, scheduler=params.scheduler_used, progress=False)
    sched = params.scheduler_used
    return Result(spec, res.table, summarize(res.table, spec), res.wall_s, store, sched)


MIN_SEEDS = 20
"""Seeds per cell below which the notes say the controllers are not compared."""

_PAIR_KEYS = ["scene", "speed_m_s", "replicate"]


def run_table(result: Result) -> pd.DataFrame:
    """The run table with each run's ``success`` and its ISE x+y (``ise_mm2s``) added."""
    t = result.table.copy()
    t["success"] = success(t)
    t["ise_mm2s"] = t["ise_x_mm2s"] + t["ise_y_mm2s"]
    return t


def nominal(table: pd.DataFrame, spec: SweepSpec) -> pd.DataFrame:
    """Runs at the nominal value (first listed) of every disturbance axis."""
    mask = np.ones(len(table), dtype=bool)
    for axis, values in spec.axes.items():
        mask &= (table[axis] == values[0]).to_numpy()
    return table[mask]


def nominal_stats(nom: pd.DataFrame) -> dict[str, dict[str, float]]:
    """Per controller at the nominal (``nom``: :func:`nominal` of :func:`run_table`).

    Returns
    -------
    dict of str to dict
        ``successes`` and ``runs`` (counts), ``success_lo``, ``success_hi`` (95 % Wilson
        interval of the rate), ``ise_runs`` (runs not stopped, the ones averaged) and
        ``ise``, ``ise_lo``, ``ise_hi`` (their mean ISE x+y with its 95 % t interval,
        mm²·s).
    """
    from magcarrier.sweep.summary import mean_ci, wilson

    out = {}
    for ctrl, g in nom.groupby("controller", sort=False):
        k, n = int(g["success"].sum()), len(g)
        lo, hi = wilson(k, n)
        ok = g["ise_mm2s"][g["outcome"] == "ok"].to_numpy(dtype=float)
        m, mlo, mhi = mean_ci(ok)
        out[ctrl] = {
            "successes": k,
            "runs": n,
            "success_lo": lo,
            "success_hi": hi,
            "ise_runs": int(np.isfinite(ok).sum()),  # the runs mean_ci averages
            "ise": m,
            "ise_lo": mlo,
            "ise_hi": mhi,
        }
    return out


def lowest_success(result: Result) -> list[tuple[str, str, pd.Series, bool]]:
    """Per varied axis and controller, the summary row of its lowest success rate.

    Returns
    -------
    list of (axis, controller, row, tie)
        ``row`` is the summary row (``value``, ``success_rate``, ``n``, ``success_lo``,
        ``success_hi``); ``tie`` is True when the rate is the same at every value.
    """
    s = result.summary
    out = []
    for axis in result.spec.axes:
        part = s[s["axis"] == axis]
        if part.empty:
            continue
        for ctrl, g in part.groupby("controller", sort=False):
            worst = g.loc[g["success_rate"].idxmin()]
            tie = bool(np.all(g["success_rate"] == worst["success_rate"]))
            out.append((axis, ctrl, worst, tie))
    return out


def mpc_names(spec: SweepSpec) -> tuple[list[str], list[str]]:
    """Names of the MPC-kind controllers and of the others, in spec order."""
    mpc = [c.name for c in spec.controllers if c.kind == "mpc"]
    return mpc, [c.name for c in spec.controllers if c.kind != "mpc"]


def paired_difference(
    nom: pd.DataFrame, a: str, b: str, metric: str = "ise_mm2s"
) -> tuple[int, float, float, float]:
    """``metric`` of ``a`` minus ``b`` over nominal runs matched on scene, speed and seed,
    both not stopped: (pairs, mean, 95 % t interval lo, hi), in the metric's unit."""
    from magcarrier.sweep.summary import mean_ci

    ok = nom[nom["outcome"] == "ok"]
    x = ok[ok["controller"] == a].set_index(_PAIR_KEYS)[metric]
    y = ok[ok["controller"] == b].set_index(_PAIR_KEYS)[metric]
    d = (x - y).dropna()
    m, lo, hi = mean_ci(d.to_numpy())
    return len(d), m, lo, hi


def tables(result: Result) -> dict[str, dict[str, Any]]:
    """The summary table (CSV); the run table itself is the sweep's Parquet file."""
    s = result.summary
    return {"robustness_summary": {c: s[c].to_numpy() for c in s.columns}}
