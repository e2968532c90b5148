"""Fig 13: rig tracking experiments, analysed from whatever datasets it is given.

:func:`run` loads rig datasets (:func:`magcarrier.rig.load`: the shipped simulated-rig
runs by default, or any recorded runs) and, per run, computes from the data alone

* the ISE per axis over the whole run (the paper's Fig 13D-F number) and after the
  start transient, the RMS tracking error after it, the steady-state error and the
  largest deviation;
* the **start transient** (:func:`magcarrier.analysis.lag.start_transient`): the tracking
  error's *late level* is its median over the second half of the reference's motion; when
  the error, averaged over ``Params.smooth_s``, leaves the band of ``Params.settle_factor``
  times that level in the first quarter of the motion, the transient lasts until it first
  comes back into the band (for a pure lag the error only grows toward its steady value,
  so the transient is empty; later excursions, e.g. at bends, are tracking, not start-up);
* a **first-order-lag model** of the particle behind the reference after the transient,
  ``τ·dp/dt = r − p`` per axis from the measured position at its end (one ``τ`` per run,
  :func:`magcarrier.analysis.lag.fit_lag`); its fit quality is the share of the tracking
  error's energy the model explains (``1 − Σ(p̂ − p)² / Σ(r − p)²``);
* the ``τ`` that the paper's ISE (:data:`magcarrier.paper.FIG13_PAPER_ISE`) implies on
  the *same* reference (:func:`magcarrier.analysis.lag.implied_tau`, per axis);
* what the run is evidence of and what was fitted for it, from its ``meta.json``: the rig
  (``"rig": "simulated"`` with its board: the real firmware in simavr, a simulated plant
  and camera) and where its gains came from with their recorded provenance
  (:func:`~magcarrier.rig.run.run_info.fitted_to_paper`: the gains, when that provenance
  says they were chosen to match a result of the paper).

With ``Params.mechanism`` it also runs the counterfactual loops of
:mod:`magcarrier.experiments.fig13_mechanism` (square-law against linear actuation on the
same path, in the model) and reads the paper's own trend, so the report can say what
the flat ISE of a proportional loop on pulling coils does and does not explain.

:mod:`magcarrier.reporting.sections.rig_tracking` turns these into the report rows, notes
and figures; every sentence is built from the numbers, so a dataset it has never seen gets
its own text. Runs that are not complete (state ``interrupted`` / ``killed`` /
``truncated`` / ``corrupt``) are marked in every row and left out of the comparisons.

The per-run digest that ``magcarrier rig replay`` prints is
:func:`magcarrier.rig.run.run_info.run_metrics` (its figure:
:func:`magcarrier.reporting.sections.rig_tracking.replay_figure`); it and
:func:`~magcarrier.rig.run.run_info.dataset_scene` are reached here by the report section,
which imports no rig module.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from magcarrier import paper
from magcarrier.analysis.lag import LagFit, fit_lag, implied_tau, lag_response, start_transient
from magcarrier.control.metrics import (
    M2_TO_MM2,
    M_TO_UM,
    collisions,
    max_deviation,
    steady_state_error,
)
from magcarrier.experiments import fig13_mechanism
from magcarrier.resources import source_root
from magcarrier.rig.run.dataset import DatasetError, RigDataset, load
from magcarrier.rig.run.loop import latency_summary
from magcarrier.rig.run.run_info import (
    dataset_scene,
    dataset_state,
    fitted_to_paper,
    gains_provenance,
    paced_in_real_time,
    run_group,
    run_metrics,
)
from magcarrier.validation import ParameterError, require, require_positive

__all__ = [
    "SHIPPED_RUNS",
    "Params",
    "Result",
    "RunAnalysis",
    "analyse",
    "dataset_scene",
    "gain_motion_pct",
    "run",
    "run_metrics",
    "shipped_datasets",
    "tables",
]

SHIPPED_RUNS = ("paper-anpid", "paperlike-pid")
"""Run-name stems of the shipped datasets (``data/rig/<UTC>-<stem>-<speed>um``): the
rig-like loop (``RIG_GAINS``) and the paper-like loop (``data/gains/rig_paperlike.json``)."""


def _uniform(t: NDArray, *series: NDArray) -> tuple[NDArray, list[NDArray]]:
    """Resample (n, 2) series on a uniform grid at the median frame period (NaN rows skipped)."""
    h = float(np.median(np.diff(t)))
    tu = t[0] + h * np.arange(round((t[-1] - t[0]) / h) + 1)
    out = []
    for s in series:
        ok = np.all(np.isfinite(s), axis=1)
        out.append(np.column_stack([np.interp(tu, t[ok], s[ok, k]) for k in range(s.shape[1])]))
    return tu, out


# -- the experiment -------------------------------------------------------------------------


@dataclass(frozen=True)
class Params:
    """Inputs of the Fig 13 analysis.

    Parameters
    ----------
    datasets : tuple of path
        Run folders; empty: every shipped run of :data:`SHIPPED_RUNS` under ``data/rig``.
    scene : str, optional
        Scene name or TOML file for the collision check (default: each run's recorded scene).
    window : float
        Steady-state window at the end of a run, s (> 0).
    settle_factor : float
        Start transient band, times the late tracking error (> 1).
    smooth_s : float
        Smoothing of the error for the transient, s (> 0).
    table_step : int
        Keep every ``table_step``-th frame in the per-run CSV tables (>= 1).
    mechanism : fig13_mechanism.Params or None
        The counterfactual loops to run beside the runs (None: none).
    """

    datasets: tuple[str | Path, ...] = ()
    scene: str | None = None
    window: float = 1.0
    settle_factor: float = 3.0
    smooth_s: float = 0.5
    table_step: int = 1
    mechanism: fig13_mechanism.Params | None = field(default_factory=fig13_mechanism.Params)

    def __post_init__(self) -> None:
        require_positive("window", self.window)
        require(self.settle_factor > 1, "settle_factor", self.settle_factor, "> 1")
        require_positive("smooth_s", self.smooth_s)
        require(
            isinstance(self.table_step, int) and self.table_step >= 1,
            "table_step",
            self.table_step,
            "an integer >= 1",
        )


@dataclass(frozen=True, eq=False)
class RunAnalysis:
    """Everything computed for one run (SI; edge units only in the report).

    ``t``, ``ref``, ``pos`` and ``model`` are on the uniform frame grid; ``gains`` holds
    ``kp``/``ki``/``kd`` per axis (shape (m, 2), at the recorded frame times ``gains_t``)
    when the dataset recorded them. ``rig`` and ``board`` are the ``meta.json`` record of
    what ran (``"simulated"``, ``"simavr"``), ``duration`` the reference's (s), and
    ``gains_from`` / ``fitted`` where its gains came from and what of them was fitted to
    the paper (:func:`~magcarrier.rig.run.run_info.fitted_to_paper`; None: nothing).
    """

    name: str
    group: str
    state: str
    outcome: str
    speed: float
    frames: int
    t: NDArray[np.float64]
    ref: NDArray[np.float64]
    pos: NDArray[np.float64]
    model: NDArray[np.float64]
    gains: dict[str, NDArray[np.float64]]
    gains_t: NDArray[np.float64]
    controller: str
    scene: Any
    ise: NDArray[np.float64]
    ise_after: NDArray[np.float64]
    transient: float
    rms_after: float
    sse: float
    max_dev: float
    collided: bool | None
    lag: LagFit
    latency_p99: float | None
    dropped_frames: int
    paced: bool = True
    paper_ise: tuple[float, float] | None = None
    implied_tau: tuple[float, float] | None = None
    rig: str | None = None
    board: str | None = None
    duration: float = float("nan")
    gains_from: str | None = None
    fitted: str | None = None

    @property
    def complete(self) -> bool:
        """The run finished normally (its numbers are comparable)."""
        return self.state == "complete"

    @property
    def ise_start_share(self) -> float:
        """Share of the whole-run ISE (both axes) accumulated in the start transient."""
        tot = float(np.sum(self.ise))
        return float(1.0 - np.sum(self.ise_after) / tot) if tot > 0 else 0.0

    @property
    def speed_um(self) -> int:
        """Reference speed, µm/s, rounded."""
        return round(self.speed * 1e6)


@dataclass(frozen=True, eq=False)
class Result:
    """The analysed runs, in the order given, and the folders that could not be read.

    ``unreadable`` holds ``(folder name, state, reason)`` of each corrupt dataset;
    ``mechanism`` the counterfactual loops (:mod:`magcarrier.experiments.fig13_mechanism`),
    None when ``Params.mechanism`` is None.
    """

    params: Params
    runs: list[RunAnalysis] = field(default_factory=list)
    unreadable: list[tuple[str, str, str]] = field(default_factory=list)
    mechanism: fig13_mechanism.Result | None = None

    def groups(self) -> dict[str, list[RunAnalysis]]:
        """Runs by group (run name without the speed), each sorted by speed."""
        out: dict[str, list[RunAnalysis]] = {}
        for r in self.runs:
            out.setdefault(r.group, []).append(r)
        return {g: sorted(rs, key=lambda r: r.speed) for g, rs in out.items()}


def shipped_datasets() -> list[Path]:
    """The shipped run folders of :data:`SHIPPED_RUNS` (newest per speed), sorted."""
    root = source_root()
    if root is None:
        raise ParameterError("datasets", (), "run folders (no source checkout with data/rig)")
    out = []
    for stem in SHIPPED_RUNS:
        by_speed: dict[str, Path] = {}
        for p in sorted((root / "data" / "rig").glob(f"*-{stem}-*um")):
            by_speed[p.name.rsplit("-", 1)[-1]] = p
        out += [by_speed[k] for k in sorted(by_speed, key=lambda s: -float(s[:-2]))]
    return out


def _paper_ise(speed: float) -> tuple[float, float] | None:
    for v, xy in paper.FIG13_PAPER_ISE.items():
        if abs(v - speed) < 1e-6:
            return xy
    return None


def analyse(ds: RigDataset, params: Params, scene: Any = None) -> RunAnalysis:
    """Analyse one dataset (see the module docstring for the definitions).

    Raises
    ------
    ParameterError
        When the run has fewer than 10 frames with a position.
    """
    t = ds["t_s"]
    est = ds.xy("est")
    ok = np.isfinite(t) & np.all(np.isfinite(est), axis=1)
    require(int(ok.sum()) >= 10, "dataset", ds.path.name, "a run with >= 10 frames with a position")
    t, ref_raw, est = t[ok], ds.xy("ref")[ok], est[ok]
    tu, (ref, pos) = _uniform(t, ref_raw, est)
    h = float(tu[1] - tu[0])
    err = np.linalg.norm(ref - pos, axis=1)
    step = np.linalg.norm(np.diff(ref, axis=0), axis=1)
    moving = np.concatenate([[False], step > 1e-12])
    ts = start_transient(
        tu, err, moving, settle_factor=params.settle_factor, smooth_s=params.smooth_s
    )
    late = tu - tu[0] >= ts
    e2 = (ref - pos) ** 2
    k0 = int(np.argmax(late)) if late.sum() >= 10 else 0
    lag = fit_lag(tu[k0:], ref[k0:], pos[k0:])
    speed = float(ds.meta.get("reference", {}).get("speed_m_s", float("nan")))
    pise = _paper_ise(speed)
    implied = None
    if pise is not None:
        implied = tuple(implied_tau(tu, ref, pise[k] / M2_TO_MM2, k) for k in (0, 1))
    sc = scene if scene is not None else dataset_scene(ds)
    timing = latency_summary(ds["latency_s"], ds["period_s"])
    drops = ds["dropped_frames"][np.isfinite(ds["dropped_frames"])]
    gains = {
        g: np.column_stack([ds[f"{g}_x"], ds[f"{g}_y"]])[ok]
        for g in ("kp", "ki", "kd")
        if f"{g}_x" in ds.columns and np.any(np.isfinite(ds[f"{g}_x"]))
    }
    return RunAnalysis(
        name=ds.path.name,
        group=run_group(ds),
        state=dataset_state(ds),
        outcome=ds.outcome,
        speed=speed,
        frames=ds.n_rows,
        t=tu,
        ref=ref,
        pos=pos,
        model=np.concatenate([pos[:k0], lag_response(tu[k0:], ref[k0:], pos[k0], lag.tau)]),
        gains=gains,
        gains_t=t,
        controller=str(ds.meta.get("controller", {}).get("kind", "unknown")),
        scene=sc,
        ise=np.sum(e2, axis=0) * h,
        ise_after=np.sum(e2[late], axis=0) * h,
        transient=ts,
        rms_after=float(np.sqrt(np.mean(np.sum(e2[late], axis=1)))) if late.any() else 0.0,
        sse=float(steady_state_error(t, est[:, None], ref_raw[-1:], np.array([t[-1]]), params.window)[0]),
        max_dev=float(max_deviation(t, ref_raw[:, None], est[:, None])[0]),
        collided=None if sc is None else bool(collisions(sc, est[:, None])[0]),
        lag=lag,
        latency_p99=timing["latency_p99_s"],
        dropped_frames=int(drops.max()) if drops.size else 0,
        paced=paced_in_real_time(ds),
        paper_ise=pise,
        implied_tau=implied,  # type: ignore[arg-type]
        rig=None if ds.meta.get("rig") is None else str(ds.meta["rig"]),
        board=(ds.meta.get("board") or {}).get("kind") if isinstance(ds.meta.get("board"), dict) else None,
        duration=float(ds.meta.get("reference", {}).get("duration_s", t[-1] - t[0])),
        gains_from=gains_provenance(ds.meta)[0],
        fitted=fitted_to_paper(ds.meta),
    )  # fmt: skip


def run(params: Params | None = None) -> Result:
    """Load and analyse the runs of ``params`` (default: the shipped ones).

    Returns
    -------
    Result

    Raises
    ------
    ParameterError
        When there is no dataset to analyse.
    DatasetError
        When a folder holds no dataset at all (a corrupt one is kept in
        ``Result.unreadable`` and reported).
    """
    params = params or Params()
    paths = list(params.datasets) or shipped_datasets()
    require(len(paths) > 0, "datasets", params.datasets, "at least one run folder")
    scene = None
    if params.scene:
        from magcarrier.planning.scene import Scene, scene_path

        scene = Scene.load(scene_path(params.scene))
    runs, unreadable = [], []
    for p in paths:
        try:
            ds = load(p)
        except DatasetError as err:
            if err.state != "corrupt":
                raise
            unreadable.append((Path(p).name, "corrupt", str(err)))
            continue
        runs.append(analyse(ds, params, scene))
    mech = None if params.mechanism is None else fig13_mechanism.run(params.mechanism)
    return Result(params, runs, unreadable, mech)


# -- what the report compares ----------------------------------------------------------------


def gain_motion_pct(runs: Sequence[RunAnalysis]) -> dict[str, tuple[float, float]]:
    """How far the recorded gains moved from their start over ``runs``.

    Parameters
    ----------
    runs : sequence of RunAnalysis
        Runs with recorded ``gains`` (others are skipped), or anything with that attribute.

    Returns
    -------
    dict of str to (float, float)
        Per gain (``kp``, ``ki``, ``kd``) that moved, the lowest and highest of
        ``gain / gain at the start − 1`` over the runs and axes, %; a gain whose start is
        zero or not finite in a run is left out of that run (no relative motion), a gain
        that did not move (a range below 1e-9 %) is left out.
    """
    out = {}
    for g in ("kp", "ki", "kd"):
        rel = []
        for r in runs:
            a = r.gains.get(g)
            if a is None or not np.all(np.isfinite(a[0])) or np.any(a[0] == 0):
                continue
            rel.append((a / a[0] - 1.0) * 100)
        if rel:
            lo = min(float(np.nanmin(x)) for x in rel)
            hi = max(float(np.nanmax(x)) for x in rel)
            if hi - lo > 1e-9:
                out[g] = (lo, hi)
    return out


def tables(res: Result) -> dict[str, dict[str, NDArray]]:
    """CSV columns: one summary row per run and each run's series (mm, s).

    Returns
    -------
    dict
        ``fig13_metrics`` and ``fig13_run_<name>``.
    """
    m = {
        "run": np.array([r.name for r in res.runs]),
        "state": np.array([r.state for r in res.runs]),
        "speed_um_s": np.array([r.speed * 1e6 for r in res.runs]),
        "ise_x_mm2s": np.array([r.ise[0] * M2_TO_MM2 for r in res.runs]),
        "ise_y_mm2s": np.array([r.ise[1] * M2_TO_MM2 for r in res.runs]),
        "transient_s": np.array([r.transient for r in res.runs]),
        "ise_after_mm2s": np.array([np.sum(r.ise_after) * M2_TO_MM2 for r in res.runs]),
        "rms_after_um": np.array([r.rms_after * M_TO_UM for r in res.runs]),
        "sse_um": np.array([r.sse * M_TO_UM for r in res.runs]),
        "max_dev_um": np.array([r.max_dev * M_TO_UM for r in res.runs]),
        "lag_tau_s": np.array([r.lag.tau for r in res.runs]),
        "lag_explained": np.array([r.lag.explained for r in res.runs]),
        "paper_implied_tau_x_s": np.array([r.implied_tau[0] if r.implied_tau else np.nan for r in res.runs]),
        "paper_implied_tau_y_s": np.array([r.implied_tau[1] if r.implied_tau else np.nan for r in res.runs]),
    }  # fmt: skip
    out: dict[str, dict[str, NDArray]] = {"fig13_metrics": m}
    if res.mechanism is not None:
        out.update(fig13_mechanism.tables(res.mechanism))
    k = res.params.table_step
    for r in res.runs:
        out[f"fig13_run_{r.name}"] = {
            "t_s": r.t[::k],
            "ref_x_mm": r.ref[::k, 0] * 1e3,
            "ref_y_mm": r.ref[::k, 1] * 1e3,
            "x_mm": r.pos[::k, 0] * 1e3,
            "y_mm": r.pos[::k, 1] * 1e3,
            "lag_model_x_mm": r.model[::k, 0] * 1e3,
            "lag_model_y_mm": r.model[::k, 1] * 1e3,
        }
    return out
