"""Robustness study: success rate and tracking error over a Monte-Carlo sweep, per controller.

The sweep (:mod:`magcarrier.sweep`) runs a TOML spec (default ``data/sweeps/small.toml``:
PID vs A-NPID with their tuned gains on the full four-coil model, one axis at a time
around a nominal: meniscus strength, measurement noise, camera latency, core-factor
mismatch; 20 seeds per cell) on dask.distributed; this module turns its run table into
the report: success rates with 95 % Wilson intervals and mean errors with 95 % t
intervals against each varied axis, per controller. Every number in the notes is read
from the table.

:func:`run` (``Params`` → :class:`Result`); :func:`section`, :func:`tables`,
:func:`figures` report it.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from magcarrier.reporting.report import Row
from magcarrier.resources import source_root
from magcarrier.sweep import SweepSpec, load_spec, run_sweep, summarize
from magcarrier.sweep.summary import success
from magcarrier.validation import ParameterError, require

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = [
    "Params",
    "Result",
    "figures",
    "find_spec",
    "run",
    "save_sweep_figures",
    "section",
    "tables",
]


def find_spec(spec: str | Path) -> Path:
    """A spec file: a path, or the name of a shipped spec (``data/sweeps/<name>.toml``)."""
    p = Path(spec)
    if p.is_file():
        return p
    root = source_root()
    here = Path(__file__).resolve().parents[1]
    for folder in [*([root / "data" / "sweeps"] if root else []), here / "_data" / "sweeps"]:
        cand = folder / f"{p.stem if p.suffix == '.toml' else p.name}.toml"
        if cand.is_file():
            return cand
    raise ParameterError("spec", str(spec), "a TOML file or a shipped sweep name (data/sweeps)")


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


def _nominal(table: pd.DataFrame, spec: SweepSpec) -> pd.DataFrame:
    """Runs at the nominal value (first listed) of every disturbance axis."""
    mask = np.ones(len(table), dtype=bool)
    for axis, values in spec.axes.items():
        mask &= (table[axis] == values[0]).to_numpy()
    return table[mask]


def section(result: Result) -> tuple[list[Row], str]:
    """Report rows (success and ISE per controller at the nominal and at each axis's
    worst value) and notes; every number is read from the run table."""
    from magcarrier.sweep.summary import mean_ci, wilson

    t = result.table.copy()
    t["success"] = success(t)
    t["ise_mm2s"] = t["ise_x_mm2s"] + t["ise_y_mm2s"]
    nom = _nominal(t, result.spec)
    rows: list[Row] = []
    for ctrl, g in nom.groupby("controller", sort=False):
        k, n = int(g["success"].sum()), len(g)
        lo, hi = wilson(k, n)
        m, mlo, mhi = mean_ci(g["ise_mm2s"][g["outcome"] == "ok"])
        rows.append(
            Row(
                "robustness",
                f"success rate, {ctrl}, nominal",
                "not studied",
                round(k / n, 3),
                "fraction",
                f"{k}/{n} runs; 95 % CI [{lo:.2f}, {hi:.2f}]",
            )
        )
        rows.append(
            Row(
                "robustness",
                f"ISE x+y, {ctrl}, nominal",
                "not studied",
                float(f"{m:.3g}"),
                "mm²·s",
                f"mean of {n} runs; 95 % CI [{mlo:.3g}, {mhi:.3g}]",
            )
        )
    s = result.summary
    for axis in result.spec.axes:
        part = s[s["axis"] == axis]
        if part.empty:
            continue
        for ctrl, g in part.groupby("controller", sort=False):
            worst = g.loc[g["success_rate"].idxmin()]
            tie = bool(np.all(g["success_rate"] == worst["success_rate"]))
            where = "at every value" if tie else f"at {axis} = {worst['value']}"
            rows.append(
                Row(
                    "robustness",
                    f"lowest success over {axis}, {ctrl}",
                    "not studied",
                    round(float(worst["success_rate"]), 3),
                    "fraction",
                    f"{where} ({int(worst['n'])} runs); 95 % CI "
                    f"[{worst['success_lo']:.2f}, {worst['success_hi']:.2f}]",
                )
            )
    spec = result.spec
    paragraphs = [
        f"Sweep `{spec.name}` ({spec.design} design, {spec.model} model): {len(t)} runs = "
        f"{len(spec.cells())} cells × {len(spec.scene_keys)} scene(s) × {len(spec.speeds)} "
        f"speed(s) × {spec.seeds} seeds, simulated in {result.wall_s:.1f} s wall "
        + (
            "in one process (serial scheduler)"
            if result.scheduler == "serial"
            else "on a dask.distributed LocalCluster"
            if result.scheduler is None
            else f"on the dask scheduler {result.scheduler}"
        )
        + "; replicate r uses seed base_seed + r in every cell, so the controllers are "
        "compared on the same noise.",
        "A run succeeds when it reaches the goal without collision and is not stopped by "
        f"the run monitor; overall {int(t['success'].sum())}/{len(t)} runs succeeded, "
        f"{int((t['outcome'] != 'ok').sum())} were stopped "
        f"({', '.join(f'{k}: {v}' for k, v in t['outcome'].value_counts().items())}).",
        "Intervals: success rate 95 % Wilson score; error means 95 % Student t over the runs "
        "that were not stopped. Values on one axis pool the runs at that value over the "
        "other axes (in a one-at-a-time design the other axes stay at their nominal).",
    ]
    return rows, "\n\n".join(paragraphs)


def tables(result: Result) -> dict[str, dict[str, Any]]:
    """The summary table (CSV); the run table itself is the sweep's Parquet file."""
    s = result.summary
    return {"robustness_summary": {c: s[c].to_numpy() for c in s.columns}}


def figures(result: Result) -> dict[str, Figure]:
    """Success rate and ISE against each varied axis, per controller (95 % CIs)."""
    from magcarrier.plotting.robustness import plot_robustness_error, plot_robustness_success

    return {
        "robustness_success": plot_robustness_success(result.summary),
        "robustness_error": plot_robustness_error(result.summary, "ise_mm2s"),
    }


def save_sweep_figures(table: pd.DataFrame, out_dir: str | Path) -> list[Path]:
    """Draw and save the two figures of a run table into ``out_dir`` (the CLI's figures)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from magcarrier.artifacts import save_figure
    from magcarrier.plotting.robustness import plot_robustness_error, plot_robustness_success

    summ = summarize(table)
    paths = []
    for stem, fig in {
        "robustness_success": plot_robustness_success(summ),
        "robustness_error": plot_robustness_error(summ, "ise_mm2s"),
    }.items():
        paths.append(save_figure(fig, out_dir, stem))
        plt.close(fig)
    return paths
