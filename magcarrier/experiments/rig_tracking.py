"""Fig 13: rig tracking experiments, analysed from whatever datasets it is given.

:func:`run` loads rig datasets (:func:`magcarrier.rig.load`: the shipped simulated-rig
runs by default, or any recorded runs) and, per run, computes from the data alone

* the ISE per axis over the whole run (the paper's Fig 13D-F number) and after the
  start transient, the RMS tracking error after it, the steady-state error and the
  largest deviation;
* the **start transient**: the tracking error's *late level* is its median over the
  second half of the reference's motion; when the error, averaged over
  ``Params.smooth_s``, leaves the band of ``Params.settle_factor`` times that level in the
  first quarter of the motion, the transient lasts until it first comes back into the
  band (for a pure lag the error only grows toward its steady value, so the transient is
  empty; later excursions, e.g. at bends, are tracking, not start-up);
* a **first-order-lag model** of the particle behind the reference after the transient,
  ``τ·dp/dt = r − p`` per axis from the measured position at its end (one ``τ`` per run,
  least squares with :func:`scipy.optimize.least_squares`); its fit quality is the share
  of the tracking error's energy the model explains (``1 − Σ(p̂ − p)² / Σ(r − p)²``);
* the ``τ`` that the paper's ISE (:data:`magcarrier.paper.FIG13_PAPER_ISE`) implies on
  the *same* reference (a root of the lag model's ISE against ``τ``, per axis).

:func:`section` turns these into the report rows and notes; every sentence is built from
the numbers, so a dataset it has never seen gets its own text. Runs that are not
complete (state ``interrupted`` / ``killed`` / ``truncated`` / ``corrupt``) are marked
in every row and left out of the comparisons.

:func:`run_metrics` is the per-run digest that ``magcarrier rig replay`` prints.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq, least_squares
from scipy.signal import lfilter

from magcarrier import paper
from magcarrier.control.metrics import (
    M2_TO_MM2,
    M_TO_UM,
    collisions,
    ise,
    max_deviation,
    steady_state_error,
)
from magcarrier.reporting.report import Row
from magcarrier.resources import source_root
from magcarrier.rig.dataset import DatasetError, RigDataset, load
from magcarrier.rig.loop import latency_summary
from magcarrier.validation import ParameterError, require, require_positive

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = [
    "SHIPPED_RUNS",
    "Params",
    "Result",
    "RunAnalysis",
    "dataset_scene",
    "dataset_state",
    "figures",
    "fit_lag",
    "lag_ise",
    "lag_response",
    "paced_in_real_time",
    "replay_figure",
    "run",
    "run_metrics",
    "section",
    "start_transient",
    "tables",
]

SHIPPED_RUNS = ("paper-anpid", "paperlike-pid")
"""Run-name stems of the shipped datasets (``data/rig/<UTC>-<stem>-<speed>um``): the
rig-like loop (``RIG_GAINS``) and the paper-like loop (``data/gains/rig_paperlike.json``)."""

GROUP_LABELS = {
    "paper-anpid": "rig-like loop (A-NPID, data/gains/rig.json)",
    "paperlike-pid": "paper-like loop (P, data/gains/rig_paperlike.json)",
}
"""Report wording of the shipped run groups (others are named by their run-name stem)."""

_SPEED_SUFFIX = re.compile(r"-\d+(?:\.\d+)?um(?:-\d+)?$")
_TAU_RANGE = (1e-3, 100.0)
_LETTERS = "DEFGHIJKLMNOPQRSTUVWXYZ"


# -- dataset helpers ------------------------------------------------------------------------


def dataset_scene(ds: RigDataset) -> Any:
    """The scene recorded in the run's metadata (``None`` if absent or unreadable)."""
    from magcarrier.planning.scene import Scene

    d = ds.meta.get("scene")
    if not isinstance(d, dict):
        return None
    try:
        return Scene.from_dict(d)
    except (ValueError, KeyError, TypeError):
        return None


def dataset_state(ds: RigDataset) -> str:
    """``complete``, ``interrupted``, ``killed``, ``truncated`` or ``corrupt``.

    The loader's own ``state`` when it has one; otherwise from the metadata: a partial
    last line → truncated, a recorder that never closed → killed, an outcome other than
    reached / completed → interrupted.
    """
    state = getattr(ds, "state", None)
    if isinstance(state, str) and state:
        return state
    if ds.truncated:
        return "truncated"
    if not ds.complete:
        return "killed"
    if ds.outcome not in ("reached", "completed", "timeout"):
        return "interrupted"
    return "complete"


def paced_in_real_time(ds: RigDataset) -> bool:
    """Whether the run's camera handed frames out on its own clock, not when the loop asked.

    Parameters
    ----------
    ds : RigDataset
        A loaded run; its ``meta.json`` ``camera`` record is read.

    Returns
    -------
    bool
        ``camera.realtime`` where recorded (a simulated camera, and a replayed one since
        it records it); otherwise False for a replayed camera (its default is not paced)
        and True for anything else, no camera record included (a live camera records no
        ``realtime`` and is always paced). False means lockstep: each frame was made when
        the loop asked for it and the run went as fast as the machine allowed, so its
        latency column is the time to process a frame on a busy machine (the SET's round
        trip and the waits for a CPU included), not a real-time latency.
    """
    cam = ds.meta.get("camera") or {}
    if not isinstance(cam, dict):
        return True
    if "realtime" in cam:
        return bool(cam["realtime"])
    return cam.get("kind") != "replay"


def run_group(ds: RigDataset) -> str:
    """Run name without its speed suffix (``paper-anpid-58um`` → ``paper-anpid``)."""
    name = str(ds.meta.get("name") or ds.path.name)
    return _SPEED_SUFFIX.sub("", name)


def _uniform(t: NDArray, *series: NDArray) -> tuple[NDArray, list[NDArray]]:
    """Resample (n, 2) series on a uniform grid at the median frame period (NaN rows skipped)."""
    h = float(np.median(np.diff(t)))
    tu = t[0] + h * np.arange(round((t[-1] - t[0]) / h) + 1)
    out = []
    for s in series:
        ok = np.all(np.isfinite(s), axis=1)
        out.append(np.column_stack([np.interp(tu, t[ok], s[ok, k]) for k in range(s.shape[1])]))
    return tu, out


# -- first-order lag ------------------------------------------------------------------------


def lag_response(t: NDArray, ref: NDArray, p0: NDArray, tau: float) -> NDArray:
    """Exact response of ``τ·dp/dt = r − p`` to ``r`` linear between uniform ticks.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniform times, s (n >= 2).
    ref : ndarray, shape (n, d)
        Reference, m.
    p0 : ndarray, shape (d,)
        Position at ``t[0]``, m.
    tau : float
        Time constant, s (> 0).

    Returns
    -------
    ndarray, shape (n, d)
        The lagged position, m.
    """
    tau = require_positive("tau", tau)
    h = float(t[1] - t[0])
    a = np.exp(-h / tau)
    b = tau * (1.0 - a) / h
    # p[k+1] = a p[k] + (1 - a) r[k] + (1 - b)(r[k+1] - r[k]) (first-order hold, exact)
    y = lfilter([1.0 - b, b - a], [1.0, -a], ref - ref[0], axis=0)
    return y + ref[0] + (np.asarray(p0) - ref[0]) * a ** np.arange(len(t))[:, None]


@dataclass(frozen=True)
class LagFit:
    """A first-order lag fitted to one run.

    Attributes
    ----------
    tau : float
        Time constant, s (closed-loop rate ``1/τ``).
    tau_ci : tuple of float
        95 % interval of ``τ`` from the fit's Jacobian, s (residuals are correlated
        frame to frame, so it is optimistic).
    explained : float
        ``1 − Σ(p̂ − p)² / Σ(r − p)²``: share of the tracking error's energy the model
        explains (1: the error is the lag; ≤ 0: the lag explains nothing).
    resid_rms : float
        RMS per axis of ``p̂ − p``, m.
    at_bound : bool
        ``τ`` ended on the fit's bound (1 ms or 100 s).
    """

    tau: float
    tau_ci: tuple[float, float]
    explained: float
    resid_rms: float
    at_bound: bool


def fit_lag(t: NDArray, ref: NDArray, pos: NDArray) -> LagFit:
    """Fit ``τ`` of ``τ·dp/dt = r − p`` (both axes, from the measured start) to a run.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniform times, s.
    ref, pos : ndarray, shape (n, 2)
        Reference and measured position, m.

    Returns
    -------
    LagFit
    """
    lo, hi = np.log(_TAU_RANGE[0]), np.log(_TAU_RANGE[1])
    p0 = pos[0]

    def resid(th: NDArray) -> NDArray:  # µm, so that the solver's tolerances apply
        return (lag_response(t, ref, p0, float(np.exp(th[0]))) - pos).ravel() * M_TO_UM

    start = np.log([0.03, 0.3, 3.0, 30.0])
    best = min(start, key=lambda s: float(np.sum(resid(np.array([s])) ** 2)))
    sol = least_squares(resid, [best], bounds=([lo], [hi]), x_scale=1.0)
    tau = float(np.exp(sol.x[0]))
    n = sol.fun.size
    s2 = float(np.sum(sol.fun**2)) / max(n - 1, 1)
    jtj = float(sol.jac[:, 0] @ sol.jac[:, 0])
    sd = np.sqrt(s2 / jtj) if jtj > 0 else np.inf
    err = float(np.sum((ref - pos) ** 2)) * M_TO_UM**2
    explained = 1.0 - float(np.sum(sol.fun**2)) / err if err > 0 else 0.0
    return LagFit(
        tau=tau,
        tau_ci=(
            float(np.exp(max(sol.x[0] - 1.96 * sd, 2 * lo))),
            float(np.exp(min(sol.x[0] + 1.96 * sd, 2 * hi))),
        ),
        explained=explained,
        resid_rms=float(np.sqrt(np.mean(sol.fun**2))) / M_TO_UM,
        at_bound=bool(min(abs(sol.x[0] - lo), abs(sol.x[0] - hi)) < 1e-3),
    )


def lag_ise(t: NDArray, ref: NDArray, tau: float) -> NDArray:
    """ISE per axis of a first-order lag ``τ`` starting on ``ref``, m²·s, shape (d,)."""
    p = lag_response(t, ref, ref[0], tau)
    return np.sum((ref - p) ** 2, axis=0) * float(t[1] - t[0])


def _implied_tau(t: NDArray, ref: NDArray, target: float, axis: int) -> float:
    """``τ`` whose lag ISE on ``ref`` (one axis) equals ``target`` (m²·s); NaN if out of range."""

    def f(lt: float) -> float:
        return float(np.log(lag_ise(t, ref, float(np.exp(lt)))[axis] / target))

    lo, hi = np.log(_TAU_RANGE[0]), np.log(_TAU_RANGE[1])
    flo, fhi = f(lo), f(hi)
    if not (np.isfinite(flo) and np.isfinite(fhi)) or flo * fhi > 0:
        return float("nan")
    return float(np.exp(brentq(f, lo, hi, xtol=1e-6)))


def start_transient(
    t: NDArray, err: NDArray, moving: NDArray, *, settle_factor: float = 3.0, smooth_s: float = 0.5
) -> float:
    """End of the start transient, s after ``t[0]``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniform times, s.
    err : ndarray, shape (n,)
        Tracking error magnitude, m.
    moving : ndarray of bool, shape (n,)
        Frames while the reference moves.
    settle_factor : float
        Band: this many times the error's median over the second half of the motion.
    smooth_s : float
        Moving-average window of the error, s.

    Returns
    -------
    float
        Time from the start until the smoothed error first returns into the band after
        leaving it in the first quarter of the motion (0 if it does not leave it there).
    """
    h = float(t[1] - t[0])
    w = max(1, round(smooth_s / h))
    sm = np.convolve(err, np.ones(w) / w, mode="same")
    idx = np.flatnonzero(moving)
    if idx.size < 4:
        return 0.0
    level = settle_factor * float(np.median(err[idx[idx.size // 2 :]]))
    early = idx[idx.size // 4]
    out = np.flatnonzero(sm[: early + 1] > level)
    if out.size == 0:
        return 0.0
    back = np.flatnonzero(sm[out[0] :] <= level)
    k = int(out[0] + back[0]) if back.size else len(t) - 1
    return float(t[min(k, len(t) - 1)] - t[0])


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
    """

    datasets: tuple[str | Path, ...] = ()
    scene: str | None = None
    window: float = 1.0
    settle_factor: float = 3.0
    smooth_s: float = 0.5
    table_step: int = 1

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
    when the dataset recorded them.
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

    ``unreadable`` holds ``(folder name, state, reason)`` of each corrupt dataset.
    """

    params: Params
    runs: list[RunAnalysis] = field(default_factory=list)
    unreadable: list[tuple[str, str, str]] = field(default_factory=list)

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
        implied = tuple(_implied_tau(tu, ref, pise[k] / M2_TO_MM2, k) for k in (0, 1))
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
    return Result(params, runs, unreadable)


# -- report -----------------------------------------------------------------------------------


def _g(x: float, fmt: str = ".2g") -> str:
    """``x`` in ``fmt``, but whole numbers from 100 up (no ``1e+02``)."""
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:{fmt}}"


def _fmt_range(vals: Sequence[float], fmt: str = ".2g", unit: str = "") -> str:
    v = [x for x in vals if np.isfinite(x)]
    if not v:
        return "n/a"
    a, b = _g(min(v), fmt), _g(max(v), fmt)
    return (a if a == b else f"{a}–{b}") + (f" {unit}" if unit else "")


def _exponent(speeds: Sequence[float], values: Sequence[float]) -> float | None:
    """Power-law exponent ``n`` of ``values ∝ speed^n`` (least squares in log-log), or None
    with fewer than two distinct speeds."""
    v, y = np.asarray(speeds, dtype=float), np.asarray(values, dtype=float)
    ok = np.isfinite(v) & np.isfinite(y) & (v > 0) & (y > 0)
    if len(np.unique(np.round(v[ok], 9))) < 2:
        return None
    return float(np.polyfit(np.log(v[ok]), np.log(y[ok]), 1)[0])


def _trend_words(n: float) -> str:
    if abs(n) < 0.25:
        return "about the same at every speed"
    return "rising with the speed" if n > 0 else "falling with the speed"


def _label(group: str) -> str:
    return GROUP_LABELS.get(group, f"runs '{group}'")


def _marker(r: RunAnalysis) -> str:
    return "" if r.complete else f" [{r.state}]"


def _run_rows(r: RunAnalysis, tag: str, band: float) -> list[Row]:
    m = _marker(r)
    v = f"{r.speed_um} µm/s, {r.group}{m}"
    state = "" if r.complete else f"Run {r.state} ({r.outcome}): not comparable. "
    ise_mm = r.ise * M2_TO_MM2
    px, py = r.paper_ise if r.paper_ise else (None, None)
    imp = r.implied_tau
    imp_txt = (
        f"; the paper's ISE on this run's reference implies τ = {imp[0]:.2g} s (x) / {imp[1]:.2g} s (y)"
        if imp is not None and all(np.isfinite(imp))
        else ""
    )
    reached = r.outcome == "reached" and not r.collided
    rows = [
        Row(tag, f"ISE x, {v}", px, float(ise_mm[0]), "mm²·s", f"{state}Run {r.name}; measured (tracker) position vs reference over the whole run."),
        Row(tag, f"ISE y, {v}", py, float(ise_mm[1]), "mm²·s", state + "As above."),
        Row(tag, f"start transient, {v}", None, r.transient, "s",
            f"{state}While the error at the start exceeds {band:g}x its late median (definition in the notes); it holds {r.ise_start_share * 100:.0f} % of the ISE."),
        Row(tag, f"ISE x + y after the start transient, {v}", None, float(np.sum(r.ise_after) * M2_TO_MM2), "mm²·s", state),
        Row(tag, f"RMS tracking error after the start transient, {v}", None, r.rms_after * M_TO_UM, "µm", state + "The paper gives no number."),
        Row(tag, f"first-order-lag τ, {v}", None, r.lag.tau, "s",
            f"{state}τ·dp/dt = r − p fitted to the measured position after the start transient (95 % interval {r.lag.tau_ci[0]:.2g}–{r.lag.tau_ci[1]:.2g} s); "
            f"it explains {max(r.lag.explained, 0.0) * 100:.0f} % of the tracking error's energy (residual {r.lag.resid_rms * M_TO_UM:.2g} µm RMS){imp_txt}."),
        Row(tag, f"steady-state error, {v}", paper.FIG15_PAPER_SSE_UM["anpid"], r.sse * M_TO_UM, "µm",
            state + "Mean distance to the goal over the last 1 s of the run (paper: about 4 µm for A-NPID)."),
        Row(tag, f"reached without collision, {v}", "yes",
            "yes" if reached else f"{r.outcome}, collided={r.collided}", "",
            state + "Collision: the measured centre closer than the particle radius to an obstacle or edge."),
        Row(tag, f"loop latency p99, {v}", None, None if r.latency_p99 is None else r.latency_p99 * 1e3, "ms",
            f"{state}Frame arrival to SET acknowledged; {r.dropped_frames} dropped frames of {r.frames}."
            + ("" if r.paced else " A lockstep run (each frame made when the loop asked for it, not paced in real time): "
               "the time to process a frame on a busy machine, not a real-time latency; that is "
               "measured in `make bench`.")),
    ]  # fmt: skip
    return rows


#: Below this largest gain motion (% of its start) a run's adaptive controller is called static.
STATIC_GAINS_PERCENT = 5.0


def _gain_sentence(runs: Sequence[RunAnalysis]) -> str:
    """How far the recorded gains moved from their start over ``runs`` (% range per gain)."""
    parts = []
    widest = 0.0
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
                parts.append(f"{g} {lo:+.2g} to {hi:+.2g} %")
                widest = max(widest, abs(lo), abs(hi))
    if not parts:
        return ""
    kinds = "/".join(sorted({r.controller for r in runs}))
    text = (
        f"The {kinds} gains move from their start by " + ", ".join(parts) + " (`fig13_gains.png`)"
    )
    if widest < STATIC_GAINS_PERCENT:
        rms = max(r.rms_after for r in runs) * M_TO_UM
        text += (
            f"; with every gain within {widest:.2g} % of its start this controller acts as the fixed-gain "
            f"PI it starts as: its error after the start transient (at most {rms:.2g} µm RMS) leaves the "
            "MIT rule, whose updates are proportional to the error, almost nothing to adapt to; the gains "
            "move where the error is larger (adaptation study, `fig15b`)"
        )
    return text


def _notes(res: Result) -> str:
    groups = res.groups()
    paras = []
    incomplete = [f"{r.name} ({r.state}, outcome {r.outcome})" for r in res.runs if not r.complete]
    incomplete += [f"{name} ({state}: not analysed)" for name, state, _ in res.unreadable]
    if incomplete:
        paras.append(
            "**Incomplete runs** (marked in every row, left out of the comparisons): "
            + "; ".join(incomplete)
            + "."
        )
    paper_pairs = sorted(paper.FIG13_PAPER_ISE.items())
    paper_tot = " / ".join(f"{x + y:.2g}" for _, (x, y) in paper_pairs)
    paper_speeds = " / ".join(f"{v * 1e6:.0f}" for v, _ in paper_pairs)
    paper_n = _exponent([v for v, _ in paper_pairs], [x + y for _, (x, y) in paper_pairs]) or 0.0
    implied_all: list[float] = []
    group_tau: dict[str, float] = {}
    group_n: dict[str, float | None] = {}
    for g, rs in groups.items():
        ok = [r for r in rs if r.complete]
        if not ok:
            paras.append(f"**{_label(g)}**: no complete run.")
            continue
        tot = [float(np.sum(r.ise)) * M2_TO_MM2 for r in ok]
        taus = [r.lag.tau for r in ok]
        expl = [r.lag.explained for r in ok]
        group_tau[g] = float(np.median(taus))
        speeds = " / ".join(f"{r.speed_um}" for r in ok)
        txt = (
            f"**{_label(g)}** ({len(ok)} complete run{'s' if len(ok) > 1 else ''} at {speeds} µm/s). "
            f"ISE x + y {' / '.join(f'{v:.2g}' for v in tot)} mm²·s"
        )
        n_ise = _exponent([r.speed for r in ok], tot)
        group_n[g] = n_ise
        if n_ise is not None:
            txt += f": {_trend_words(n_ise)} (ISE ∝ v^{n_ise:.2f})"
        txt += (
            f". The start transient lasts {_fmt_range([r.transient for r in ok], '.2g', 's')} and holds "
            f"{_fmt_range([r.ise_start_share * 100 for r in ok], '.0f', '%')} of the ISE; after it the RMS error is "
            f"{_fmt_range([r.rms_after * M_TO_UM for r in ok], '.2g', 'µm')}. "
            f"A first-order lag fits with τ = {_fmt_range(taus, '.2g', 's')} (closed-loop rate "
            f"{_fmt_range([1 / x for x in taus], '.2g', '/s')}) and explains "
            f"{_fmt_range([max(e, 0.0) * 100 for e in expl], '.0f', '%')} of the tracking error's energy"
        )
        n_tau = _exponent([r.speed for r in ok], taus)
        if n_tau is not None and min(expl) >= 0.5:
            txt += (
                f"; τ ∝ v^{n_tau:.2f}, so the lag alone predicts ISE ∝ v^{1 + 2 * n_tau:.2f} "
                "(an error v·τ for a time ∝ 1/v)"
            )
        if min(expl) < 0.5:
            txt += (
                ": this loop's error is mostly not a lag on the reference (start transient, "
                "disturbances, noise), so its τ is only an upper bound of the loop's delay"
            )
        txt += "."
        gs = _gain_sentence(ok)
        if gs:
            txt += " " + gs + "."
        paras.append(txt)
        for r in ok:
            if r.implied_tau is not None:
                implied_all += [x for x in r.implied_tau if np.isfinite(x)]
    cmp_txt = (
        f"**The paper's runs.** Its ISE x + y at {paper_speeds} µm/s is {paper_tot} mm²·s "
        f"({_trend_words(paper_n)}, ISE ∝ v^{paper_n:.2f})."
    )
    if implied_all and group_tau:
        lo, hi = min(implied_all), max(implied_all)
        mid = float(np.exp(np.mean(np.log(implied_all))))
        dist = {g: abs(np.log(t / mid)) for g, t in group_tau.items()}
        best = min(dist, key=dist.__getitem__)
        ratio = group_tau[best] / mid
        cmp_txt += (
            f" On the same references a first-order lag reproduces those numbers with τ = {lo:.2g}–{hi:.2g} s "
            f"(closed-loop rate {1 / hi:.2g}–{1 / lo:.2g} /s). Of the loops here, the {_label(best)} "
            f"(τ = {group_tau[best]:.2g} s) is the closest"
        )
        if 0.5 <= ratio <= 2:
            cmp_txt += (
                f", within a factor {max(ratio, 1 / ratio):.2g}: the paper's rig most likely had a loop "
                f"of that kind, a closed-loop rate of about {1 / mid:.2g} /s rather than integral action "
                "that holds the particle on the reference."
            )
        else:
            cmp_txt += (
                f" but still a factor {_g(max(ratio, 1 / ratio))} {'faster' if ratio < 1 else 'slower'}: "
                f"none of these loops is the paper's; its rig most likely had a closed-loop rate of about "
                f"{1 / mid:.2g} /s."
            )
        nb = group_n.get(best)
        if nb is not None:
            same = _trend_words(nb) == _trend_words(paper_n)
            cmp_txt += (
                f" Its ISE is {_trend_words(nb)} (v^{nb:.2f} against the paper's v^{paper_n:.2f})"
                + (
                    ": the trend's direction is reproduced."
                    if same
                    else ": the magnitude is reproduced, the trend is not."
                )
            )
        others = [g for g in group_tau if g != best]
        if others:
            cmp_txt += (
                " "
                + "; ".join(
                    f"The {_label(g)} is {_g(max(group_tau[g] / mid, mid / group_tau[g]))}x "
                    f"{'faster' if group_tau[g] < mid else 'slower'}"
                    for g in others
                )
                + "."
            )
    else:
        cmp_txt += (
            " No complete run is at one of the paper's speeds, so no loop is compared with it."
        )
    paras.append(cmp_txt)
    if res.runs:
        paras.append(
            "**Definitions.** ISE: Σ|r − p|²·Δt per axis on the frame grid. Start transient: from the start, "
            f"when the error averaged over {res.params.smooth_s:g} s exceeds {res.params.settle_factor:g}x its median over "
            "the second half of the reference's motion within the first quarter of it, until it first falls back below. τ: least-squares fit of τ·dp/dt = r − p to the measured "
            "position after the start transient, from the measured position there; the paper's implied τ solves ISE_lag(τ) = paper ISE per axis on "
            "the run's own reference. Each run's `meta.json` says what ran (board, simulated imperfections, gains)."
        )
    return "\n\n".join(paras)


def section(res: Result) -> tuple[list[Row], str]:
    """Report rows and notes of Fig 13, every number from ``res``.

    Returns
    -------
    rows : list of Row
        Per run: ISE x, y (mm²·s, beside the paper's at its speed), start transient (s),
        ISE after it (mm²·s), RMS error after it (µm), lag τ (s), SSE (µm), reached,
        latency p99 (ms); incomplete runs marked ``[state]``.
    notes : str
        Markdown: per group of runs, the trend, transient, fit and gain motion; the
        comparison with the τ the paper's ISE implies.

    Raises
    ------
    ParameterError
        When ``res`` holds no run.
    """
    require(len(res.runs) > 0, "res.runs", len(res.runs), "at least one analysed run")
    rows = [
        Row("Fig 13", f"run {name} [{state}]", None, None, "", f"Not analysed: {reason}")
        for name, state, reason in res.unreadable
    ]
    for _g, rs in res.groups().items():
        for j, r in enumerate(rs[::-1]):
            tag = f"Fig 13{_LETTERS[j] if j < len(_LETTERS) else ''}"
            rows += _run_rows(r, tag, res.params.settle_factor)
    return rows, _notes(res)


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


def figures(res: Result) -> dict[str, Figure]:
    """``fig13_rig_tracking`` per group of runs (path, x/y against time with the lag model)
    and ``fig13_gains`` when any run recorded adaptive gains."""
    from magcarrier.plotting.rig_tracking import plot_fig13_gains, plot_fig13_rig_tracking

    out = {}
    groups = res.groups()
    for i, (g, rs) in enumerate(groups.items()):
        stem = "fig13_rig_tracking" if i == 0 else f"fig13_rig_tracking_{g}"
        out[stem] = plot_fig13_rig_tracking(rs[::-1], title=_label(g))
    adaptive = [r for r in res.runs if r.gains and r.controller == "ANPID"]
    if adaptive:
        out["fig13_gains"] = plot_fig13_gains(adaptive)
    return out


# -- per-run digest (magcarrier rig replay) ----------------------------------------------------


def run_metrics(
    ds: RigDataset, scene: Any = None, *, window: float = 1.0, start_s: float = 3.0
) -> dict[str, Any]:
    """Metrics of one run in edge units (mm²·s, µm, ms).

    Parameters
    ----------
    ds : RigDataset
        The run (:func:`magcarrier.rig.dataset.load`).
    scene : magcarrier.planning.scene.Scene, optional
        For the collision check; default the one in the metadata.
    window : float
        Steady-state window at the end of the run, s.
    start_s : float
        Length of the start transient, s: ``ise_start_share`` is the part of
        the ISE (both axes) accumulated before it, ``rms_error_um_after_start``
        the RMS tracking error after it.

    Returns
    -------
    dict
        ``ise_x_mm2s``, ``ise_y_mm2s``, ``sse_um``, ``max_dev_um``,
        ``duration_s``, ``collided`` (None without a scene), the same with
        ``_truth`` from the true positions when recorded, and the timing
        ``latency_p50_ms``, ``latency_p99_ms``, ``dropped_frames``, ``frames``, and
        ``paced_in_real_time`` (:func:`paced_in_real_time`: False for a lockstep run,
        whose latency is a processing time).
    """
    if ds.n_rows < 2:
        raise ValueError(f"dataset {ds.path.name} has {ds.n_rows} rows: too few for metrics")
    scene = scene if scene is not None else dataset_scene(ds)
    t = ds["t_s"]
    ref = ds.xy("ref")
    goal = ref[-1:]
    out: dict[str, Any] = {"frames": ds.n_rows, "duration_s": float(t[-1] - t[0])}
    series = {"": ds.xy("est")}
    if np.all(np.isfinite(ds["truth_x_m"])):
        series["_truth"] = ds.xy("truth")
    for suffix, pos in series.items():
        ok = np.all(np.isfinite(pos), axis=1)
        tt, rr, pp = t[ok], ref[ok][:, None], pos[ok][:, None]
        e = ise(tt, rr, pp)[0] * M2_TO_MM2
        out[f"ise_x_mm2s{suffix}"] = float(e[0])
        out[f"ise_y_mm2s{suffix}"] = float(e[1])
        out[f"sse_um{suffix}"] = float(
            steady_state_error(tt, pp, goal, np.array([tt[-1]]), window)[0] * M_TO_UM
        )
        out[f"max_dev_um{suffix}"] = float(max_deviation(tt, rr, pp)[0] * M_TO_UM)
        out[f"collided{suffix}"] = None if scene is None else bool(collisions(scene, pp)[0])
        e2 = np.sum((rr[:, 0] - pp[:, 0]) ** 2, axis=-1)
        late = tt - tt[0] >= start_s
        total = float(np.sum(e2))
        out[f"ise_start_share{suffix}"] = float(np.sum(e2[~late]) / total) if total > 0 else 0.0
        out[f"rms_error_um_after_start{suffix}"] = (
            float(np.sqrt(np.mean(e2[late])) * M_TO_UM) if np.any(late) else float("nan")
        )
    timing = latency_summary(ds["latency_s"], ds["period_s"])
    if timing["latency_p50_s"] is not None:
        out.update(
            latency_p50_ms=timing["latency_p50_s"] * 1e3,
            latency_p99_ms=timing["latency_p99_s"] * 1e3,
        )
    drops = ds["dropped_frames"][np.isfinite(ds["dropped_frames"])]
    out["dropped_frames"] = int(drops.max()) if drops.size else 0
    out["paced_in_real_time"] = paced_in_real_time(ds)
    out["outcome"] = ds.outcome
    return out


def replay_figure(ds: RigDataset, scene: Any = None) -> Figure:
    """One run's figure for ``magcarrier rig replay --plot``: path and x(t), y(t) vs reference.

    Parameters
    ----------
    ds : RigDataset
        The run.
    scene : magcarrier.planning.scene.Scene, optional
        Drawn under the path (default: the scene in the metadata).
    """
    from magcarrier.plotting.rig_tracking import plot_run

    scene = scene if scene is not None else dataset_scene(ds)
    m = run_metrics(ds, scene)
    return plot_run(
        ds["t_s"],
        ds.xy("ref"),
        ds.xy("est"),
        scene,
        f"{ds.meta.get('name', ds.path.name)}: {ds.outcome}",
        f"ISE x {m['ise_x_mm2s']:.3g}, y {m['ise_y_mm2s']:.3g} mm²·s",
    )
