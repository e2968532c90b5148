"""Robustness study: success rate and tracking error over a Monte-Carlo sweep, per controller.

The sweep (:mod:`magcarrier.sweep`) runs a TOML spec (default ``data/sweeps/small.toml``:
PID and A-NPID with their tuned gains and the MPC (:mod:`magcarrier.control.mpc`) with
its defaults, on the full four-coil model, one axis at a time around a nominal:
meniscus strength, measurement noise, camera latency, core-factor mismatch; 20 seeds
per cell) on dask.distributed; this module turns its run table into the report:
success rates with 95 % Wilson intervals and mean errors with 95 % t intervals against
each varied axis, per controller, and for an MPC the paired difference of its ISE
from each other controller's at the nominal (runs matched on scene, speed and seed).
Every number in the notes is read from the table.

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
    "MIN_SEEDS",
    "PAIRED_METRICS",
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
        ok = g["ise_mm2s"][g["outcome"] == "ok"].to_numpy(dtype=float)
        n_ok = int(np.isfinite(ok).sum())  # the runs mean_ci averages
        m, mlo, mhi = mean_ci(ok)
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
                f"mean of the {n_ok} of {n} runs not stopped; 95 % CI [{mlo:.3g}, {mhi:.3g}]",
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
    rows += _mpc_rows(nom, result.spec)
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
        _failures(result.summary, spec),
        *_mpc_notes(nom, spec),
    ]
    if spec.seeds < MIN_SEEDS:
        paragraphs.append(
            f"Only {spec.seeds} seeds per cell (fewer than the {MIN_SEEDS} a comparison of "
            "controllers needs here): the intervals above check the pipeline, they do not "
            "rank the controllers."
        )
    return rows, "\n\n".join(paragraphs)


def _failures(summary: pd.DataFrame, spec: SweepSpec) -> str:
    """Every disturbance value at which some controller's success rate is below 1,
    with every controller's successes there (from the summary)."""
    s = summary[summary["axis"].isin(list(spec.axes))]
    where = []
    for (axis, value), g in s.groupby(["axis", "value"], sort=False):
        if (g["success_rate"] < 1).any():
            runs = ", ".join(
                f"{r.controller} {round(r.success_rate * r.n)}/{r.n}" for r in g.itertuples()
            )
            where.append(f"{axis} = {value}: {runs}")
    if not where:
        return "Every controller succeeded in every run at every value of every disturbance axis."
    others = (
        "the other axes at their nominal"
        if spec.design == "one_at_a_time"
        else "pooled over the other axes' values"
    )
    return (
        f"Where a controller fails (success rate below 1; {others}), "
        "successes per controller: " + "; ".join(where) + "."
    )


MIN_SEEDS = 20
"""Seeds per cell below which the notes say the controllers are not compared."""

_PAIR_KEYS = ["scene", "speed_m_s", "replicate"]


def _mpc_names(spec: SweepSpec) -> tuple[list[str], list[str]]:
    """Names of the MPC-kind controllers and of the others, in spec order."""
    mpc = [c.name for c in spec.controllers if c.kind == "mpc"]
    return mpc, [c.name for c in spec.controllers if c.kind != "mpc"]


PAIRED_METRICS = {"ise_mm2s": ("ISE x+y", "mm²·s"), "sse_um": ("SSE", "µm")}
"""Errors compared run by run between an MPC and the other controllers (label, unit)."""


def _paired(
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


def _mpc_rows(nom: pd.DataFrame, spec: SweepSpec) -> list[Row]:
    """Paired ISE and SSE differences at the nominal, each MPC against each other controller."""
    mpc, others = _mpc_names(spec)
    rows = []
    for metric, (label, unit) in PAIRED_METRICS.items():
        for a in mpc:
            for b in others:
                n, m, lo, hi = _paired(nom, a, b, metric)
                rows.append(
                    Row(
                        "robustness",
                        f"{label}, {a} minus {b}, nominal (paired)",
                        "not studied",
                        float(f"{m:.3g}"),
                        unit,
                        f"mean of {n} runs matched on scene, speed and seed; 95 % CI "
                        f"[{lo:.3g}, {hi:.3g}]",
                    )
                )
    return rows


def _mpc_notes(nom: pd.DataFrame, spec: SweepSpec) -> list[str]:
    """What the MPC is given, and its paired comparison at the nominal, from the table."""
    from dataclasses import fields

    from magcarrier.control.mpc import MPC

    mpc, others = _mpc_names(spec)
    if not mpc:
        return []
    d = {f.name: f.default for f in fields(MPC)}
    notes = [
        f"The MPC ({', '.join(f'`{n}`' for n in mpc)}) runs with its defaults: horizon "
        f"{d['horizon']} frames, weights λ_u = {d['input_weight']:g} and λ_Δ = "
        f"{d['rate_weight']:g}, disturbance observer T_obs = {d['observer_time']:g} s, and "
        "no solver time limit (offline: a time-limited solve would depend on the machine's "
        f"load; the rig loop uses its default {d['time_limit'] * 1e3:g} ms limit with a "
        "fallback). Its prediction model is given each cell's camera latency "
        "(latency_frames), which the PID-family controllers do not use. It runs the same "
        f"{spec.seeds} seeds per cell as the others."
    ]
    for metric, (label, unit) in PAIRED_METRICS.items():
        parts = []
        for a in mpc:
            for b in others:
                n, m, lo, hi = _paired(nom, a, b, metric)
                if not np.isfinite(lo):
                    verdict = "too few pairs for an interval"
                elif hi < 0:
                    verdict = f"{a} lower"
                elif lo > 0:
                    verdict = f"{b} lower"
                else:
                    verdict = "no difference resolved"
                parts.append(
                    f"{a} − {b}: {m:.3g} {unit}, 95 % CI [{lo:.3g}, {hi:.3g}] over {n} pairs "
                    f"({verdict})"
                )
        notes.append(f"Nominal {label}, paired differences: " + "; ".join(parts) + ".")
    return notes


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
