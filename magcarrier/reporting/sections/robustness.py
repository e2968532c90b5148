"""Report section of the robustness sweep: rows, notes and the two figures.

Presents :class:`magcarrier.experiments.robustness.Result`: success and ISE per
controller at the nominal and at each axis's worst value, where controllers fail, and
the MPC's paired comparison; :func:`save_sweep_figures` draws the same figures for the
``magcarrier sweep`` command from a bare run table.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from magcarrier.analysis.statistics import zero_spread
from magcarrier.experiments.robustness import (
    MIN_SEEDS,
    Result,
    lowest_success,
    mpc_names,
    nominal,
    nominal_stats,
    paired_difference,
    run_table,
)
from magcarrier.reporting.claims import judge
from magcarrier.reporting.labels import Arm, display_name, setup_label, where_text
from magcarrier.reporting.numbers import span_text
from magcarrier.reporting.report import Row
from magcarrier.sweep import SweepSpec, summarize
from magcarrier.sweep.summary import stokes_range
from magcarrier.validation import require

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["PAIRED_METRICS", "controller_name", "figures", "save_sweep_figures", "section"]

PAIRED_METRICS = {"ise_mm2s": ("ISE x+y", "mm²·s"), "sse_um": ("SSE", "µm")}
"""Errors compared run by run between an MPC and the other controllers (label, unit)."""


def controller_name(spec: SweepSpec, name: str) -> str:
    """A sweep controller's name in the report: its kind's display name, with the spec's
    name when that is not the kind (two controllers of one kind).

    Parameters
    ----------
    spec : SweepSpec
    name : str
        A controller's name in ``spec``.

    Returns
    -------
    str
        E.g. ``"A-NPID"``, ``"A-NPID (anpid_fast)"``.

    Raises
    ------
    ParameterError
        When ``spec`` has no controller ``name``.
    """
    kinds = {c.name: c.kind for c in spec.controllers}
    require(name in kinds, "controller", name, f"one of {tuple(kinds)}")
    shown = display_name(kinds[name])
    return shown if name == kinds[name] else f"{shown} ({name})"


def _arms(spec: SweepSpec) -> dict[str, Arm]:
    """Controller name → its display name and gain file (the MPC: its defaults)."""
    return {c.name: Arm(controller_name(spec, c.name), c.gains or "defaults")
            for c in spec.controllers}  # fmt: skip


def _plant(spec: SweepSpec) -> str:
    """The labels' plant: the sweep's model, name and seeds per cell."""
    return f"{spec.model} model, sweep {spec.name}, {spec.seeds} seeds"


def _where(spec: SweepSpec, values: str) -> str:
    """The labels' place: the disturbance values (``values``), the paths and speeds pooled."""
    return f"{values}, {where_text('/'.join(spec.scene_keys), spec.speeds)}"


def section(result: Result) -> tuple[list[Row], str]:
    """Report rows (success and ISE per controller at the nominal and at each axis's
    worst value) and notes; every number is read from the run table."""
    t = run_table(result)
    spec = result.spec
    nom = nominal(t, spec)
    arms, plant, at_nominal = _arms(spec), _plant(spec), _where(spec, "nominal")
    rows: list[Row] = []
    for ctrl, st in nominal_stats(nom).items():
        k, n = st["successes"], st["runs"]
        rows.append(
            Row(
                "robustness",
                setup_label("success rate", arms[ctrl], plant, at_nominal),
                "not studied",
                round(k / n, 3),
                "fraction",
                f"{k}/{n} runs; 95 % CI [{st['success_lo']:.2f}, {st['success_hi']:.2f}]",
                judge(None, round(k / n, 3)),
            )
        )
        rows.append(
            Row(
                "robustness",
                setup_label("mean ISE x+y", arms[ctrl], plant, at_nominal),
                "not studied",
                float(f"{st['ise']:.3g}"),
                "mm²·s",
                f"mean of the {st['ise_runs']} of {n} runs not stopped; 95 % CI "
                f"[{span_text(st['ise_lo'], st['ise_hi'], 3, sep=', ')}]",
                judge(None, float(f"{st['ise']:.3g}")),
            )
        )
    for axis, ctrl, worst, tie in lowest_success(result):
        where = "at every value" if tie else f"at {axis} = {worst['value']}"
        rows.append(
            Row(
                "robustness",
                setup_label("lowest success rate", arms[ctrl], plant, _where(spec, f"over {axis}")),
                "not studied",
                round(float(worst["success_rate"]), 3),
                "fraction",
                f"{where} ({int(worst['n'])} runs); 95 % CI "
                f"[{worst['success_lo']:.2f}, {worst['success_hi']:.2f}]",
                judge(None, round(float(worst["success_rate"]), 3)),
            )
        )
    rows += _mpc_rows(nom, spec)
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
        *_stokes_note(t),
        *_mpc_notes(nom, spec),
    ]
    if spec.seeds < MIN_SEEDS:
        paragraphs.append(
            f"Only {spec.seeds} seeds per cell (fewer than the {MIN_SEEDS} a comparison of "
            "controllers needs here): the intervals above check the pipeline, they do not "
            "rank the controllers."
        )
    return rows, "\n\n".join(paragraphs)


def _stokes_note(t: pd.DataFrame) -> list[str]:
    """Whether the sweep's runs stayed where the plant's Stokes drag holds (from the run
    table's peak Reynolds numbers); nothing for a table that does not record them."""
    from magcarrier.physics.particle import STOKES_RE_MAX

    st = stokes_range(t)
    if st is None:
        return []
    if st.over == 0:
        return [
            f"Every run stayed within Stokes drag's range: the particle's peak Reynolds "
            f"number (Eq 11) is at most {st.peak:.2g} over the logged frames (the bound: "
            f"{STOKES_RE_MAX:g}; a run the monitor stopped is counted up to its stop)."
        ]
    return [
        f"{st.over} of {st.runs} runs passed Stokes drag's range (peak Reynolds number, Eq 11, "
        f"above {STOKES_RE_MAX:g}, up to {st.peak:.3g}; the run monitor stopped "
        f"{st.over_stopped} of them, whose peaks, before the stop, are lower bounds): those "
        "rows rest on a drag model outside its range."
    ]


def _failures(summary: pd.DataFrame, spec: SweepSpec) -> str:
    """Every disturbance value at which some controller's success rate is below 1,
    with every controller's successes there (from the summary)."""
    s = summary[summary["axis"].isin(list(spec.axes))]
    where = []
    for (axis, value), g in s.groupby(["axis", "value"], sort=False):
        if (g["success_rate"] < 1).any():
            runs = ", ".join(
                f"{controller_name(spec, r.controller)} {round(r.success_rate * r.n)}/{r.n}"
                for r in g.itertuples()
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


def _mpc_rows(nom: pd.DataFrame, spec: SweepSpec) -> list[Row]:
    """Paired ISE and SSE differences at the nominal, each MPC against each other controller."""
    mpc, others = mpc_names(spec)
    arms, plant, at_nominal = _arms(spec), _plant(spec), _where(spec, "nominal")
    rows = []
    for metric, (label, unit) in PAIRED_METRICS.items():
        for a in mpc:
            for b in others:
                n, m, lo, hi = paired_difference(nom, a, b, metric)
                text = setup_label(
                    f"paired {label} difference", (arms[a], arms[b]), plant, at_nominal
                )
                rows.append(
                    Row(
                        "robustness",
                        text,
                        "not studied",
                        float(f"{m:.3g}"),
                        unit,
                        f"mean of {n} runs matched on scene, speed and seed; 95 % CI "
                        f"[{span_text(lo, hi, 3, sep=', ')}]",
                        judge(None, float(f"{m:.3g}")),
                    )
                )
    return rows


def _mpc_notes(nom: pd.DataFrame, spec: SweepSpec) -> list[str]:
    """What the MPC is given, and its paired comparison at the nominal, from the table."""
    from dataclasses import fields

    from magcarrier.control.mpc import MPC

    mpc, others = mpc_names(spec)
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
                n, m, lo, hi = paired_difference(nom, a, b, metric)
                sa, sb = controller_name(spec, a), controller_name(spec, b)
                if not np.isfinite(lo):
                    verdict = "too few pairs for an interval"
                elif zero_spread((lo, hi)):  # every pair alike (no noise): it measures nothing
                    verdict = (
                        "the same on every pair: an interval of zero width, no difference claimed"
                    )
                elif hi < 0:
                    verdict = f"{sa} lower on this plant"
                elif lo > 0:
                    verdict = f"{sb} lower on this plant"
                else:
                    verdict = "no difference resolved"
                parts.append(
                    f"{sa} − {sb}: {m:.3g} {unit}, 95 % CI [{span_text(lo, hi, 3, sep=', ')}] over {n} pairs "
                    f"({verdict})"
                )
        notes.append(f"Nominal {label}, paired differences: " + "; ".join(parts) + ".")
    notes.append(
        f"These pairs share a noise seed on one plant (the {spec.model} model at the sweep's "
        "nominal values), not plant draws: they rank the controllers on this plant only. "
        "Across plants drawn from a prior the MPC section compares them, paired over the draws."
    )
    return notes


def figures(result: Result) -> dict[str, Figure]:
    """Success rate and ISE against each varied axis, per controller (95 % CIs)."""
    return _summary_figures(result.summary)


def _summary_figures(summary: pd.DataFrame) -> dict[str, Figure]:
    from magcarrier.plotting.robustness import plot_robustness_error, plot_robustness_success

    return {
        "robustness_success": plot_robustness_success(summary),
        "robustness_error": plot_robustness_error(summary, "ise_mm2s"),
    }


def save_sweep_figures(table: pd.DataFrame, out_dir: str | Path) -> list[Path]:
    """Draw and save the two figures of a run table into ``out_dir`` (the CLI's figures).

    Parameters
    ----------
    table : DataFrame
        A sweep's run table (one row per run).
    out_dir : path
        Folder the PNGs are written to.

    Returns
    -------
    list of Path
        ``robustness_success.png`` and ``robustness_error.png``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from magcarrier.artifacts import save_figure

    paths = []
    for stem, fig in _summary_figures(summarize(table)).items():
        paths.append(save_figure(fig, out_dir, stem))
        plt.close(fig)
    return paths
