"""Rig calibration (issue 14): does ``rig calibrate`` find a plant it has never seen?

Each trial draws an unseen true plant for the simulated rig
(:class:`~magcarrier.rig.simulated_rig.SimRigOptions` ``truth``): each coil's effective
core factor uniformly in ``factor_range`` × the model's (so the four differ), a
camera latency of 0-``max_latency`` frames and a drift of ``drift_speed`` scale;
the wall meniscus and Brownian motion stay on (not modelled by the truth: the fit's
affine drift has to absorb the meniscus). The calibration protocol
(:mod:`magcarrier.rig.calibration_protocol`) runs through the ordinary loop on a
lockstep simulated rig (results do not depend on machine load) and
:func:`magcarrier.rig.plant_fit.fit_plant` fits the dataset. Targets: each factor
within 5 % and inside its 2σ interval in ≥ 90 % of trials, the latency exact, the
protocol ≤ 90 s of rig time.

Then the closed-loop benefit: on one mismatched plant, ``n_seeds`` seeded runs of a
straight reference with the rig's A-NPID, without and with the calibration
(``rig run --calibration``), compared by the ISE and steady-state error of the *true*
positions (mean and 95 % interval of the paired differences). A third arm, the *oracle*,
gives the host the true plant itself as its calibration: the calibration's target (the
true coil factors and latency), so a change the calibration misses can be told apart from
one that knowing the plant exactly does not make either (:data:`ARMS`).
"""

from __future__ import annotations

import json
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from magcarrier.control.metrics import M2_TO_MM2, M_TO_UM, ise, steady_state_error
from magcarrier.control.simulator import physical_core_factor
from magcarrier.reporting.report import Row
from magcarrier.rig.calibration_protocol import (
    KIND,
    CalibrationProtocol,
    DetectionTracker,
    ProtocolController,
    calibration_loop_config,
)
from magcarrier.rig.dataset import Recorder, load
from magcarrier.rig.plant_calibration import PlantCalibration
from magcarrier.rig.plant_fit import COIL_LABELS, PlantFit, fit_plant
from magcarrier.rig.simulated_rig import SimRig
from magcarrier.validation import require, require_int, require_positive

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = [
    "ALL_FOUR_2SE_COVERAGE",
    "ARMS",
    "CLOSED_LOOP_PATH",
    "COIL_TARGET_FRACTION",
    "LOCKSTEP",
    "REPRODUCE_RTOL",
    "TWO_SE_COVERAGE",
    "Params",
    "Result",
    "StudyRunError",
    "bench_record",
    "calibrate_sim",
    "closed_loop_path_length",
    "closed_loop_run",
    "draw_truth",
    "figures",
    "from_record",
    "obtain",
    "params_record",
    "run",
    "section",
    "summary",
    "tables",
    "to_record",
    "worst_coil_pass_probability",
]

LOCKSTEP = {"realtime": False, "watchdog_timeout_s": 5.0, "link_timeout_s": 2.0}
"""Simulated-rig options of the study: lockstep, with the firmware's watchdog at its
protocol maximum (5 s) and the link's timeout long enough that a loaded machine's stalls
do not trip them (results independent of machine load;
:class:`~magcarrier.rig.simulated_rig.SimRigOptions`). A *calibration* run that still
ends otherwise than ``"reached"`` raises :class:`StudyRunError` naming its outcome and
events (:func:`calibrate_sim`); a closed-loop run's outcome is returned and reported
(:func:`closed_loop_run`: ``timeout`` is a legitimate result of a mismatched plant)."""


def _event_place(event: dict[str, Any]) -> str:
    """Where an event of a dataset happened: ``at frame N``, or before the first frame
    (events recorded before the run, e.g. a failed first STATUS, have no frame)."""
    k = event.get("frame_index")
    if k is None or (isinstance(k, float) and not np.isfinite(k)):
        return "before the first frame"
    return f"at frame {int(k)}"


class StudyRunError(RuntimeError):
    """A simulated run of the study ended otherwise than ``"reached"`` (its outcome, error
    and last events are in the message): its dataset is not a trial of the study."""


def _require_reached(res: Any, what: str) -> None:
    """Raise :class:`StudyRunError` unless the loop result ``res`` of ``what`` reached."""
    if res.outcome == "reached":
        return
    ds = load(res.path)
    tail = (
        "; ".join(f"{e['kind']} {_event_place(e)}: {e['detail']}" for e in ds.events[-5:]) or "none"
    )
    raise StudyRunError(
        f"{what} ended {res.outcome!r} after {res.frames} frames "
        f"(error: {res.error or 'none'}; last events: {tail}); dataset {res.path}"
    )


TWO_SE_COVERAGE = float(2 * stats.norm.cdf(2.0) - 1)
"""Coverage of an exact 2σ interval of a normal estimate, 2Φ(2) − 1 = 0.954."""

ALL_FOUR_2SE_COVERAGE = TWO_SE_COVERAGE**4
"""Probability that four independent exact 2σ intervals all hold their truth,
(2Φ(2) − 1)⁴ = 0.830 (the 2σ condition alone: also asking each factor to be within the
tolerance can only lower it)."""

COIL_TARGET_FRACTION = 0.9
"""Issue 14's target: each coil's factor within the tolerance and inside its 2σ interval
in at least this fraction of the trials."""


def worst_coil_pass_probability(n_trials: int, coils: int = 4) -> float:
    """Chance that every coil meets :data:`COIL_TARGET_FRACTION` of ``n_trials`` trials
    when its 2σ intervals are exact (each holds its truth with :data:`TWO_SE_COVERAGE`,
    independently; the tolerance condition ignored, it can only lower the chance).

    Parameters
    ----------
    n_trials : int
        Trials, >= 1.
    coils : int
        Coils, >= 1.

    Returns
    -------
    float
        ``P(Bin(n, 0.954) >= ceil(0.9 n))`` to the power ``coils``, in [0, 1].
    """
    require_int("n_trials", n_trials, minimum=1)
    require_int("coils", coils, minimum=1)
    need = int(np.ceil(COIL_TARGET_FRACTION * n_trials - 1e-9))
    return float(stats.binom.sf(need - 1, n_trials, TWO_SE_COVERAGE) ** coils)


REPRODUCE_RTOL = 1e-9
"""Largest relative difference of trial 0's fitted factors, re-run against the record,
for which the re-run is said to reproduce it (a lockstep run is deterministic: 0 is expected)."""

CLOSED_LOOP_PATH = ((-0.8e-3, -0.4e-3), (0.8e-3, 0.4e-3))
"""The closed-loop comparison's straight reference, (2, 2) points (x, y), m
(1.789 mm long; :func:`closed_loop_path_length`)."""

QUICK_PROTOCOL = CalibrationProtocol(positions=((0.0, 0.0),), currents=(0.25,), lead_s=0.5)
"""The quick mode's protocol: one position, one current (4 pulses, about 7 s of rig time)."""


@dataclass(frozen=True)
class Params:
    """Inputs of the calibration study.

    Parameters
    ----------
    n_trials : int
        Unseen true plants calibrated, >= 1.
    n_seeds : int
        Closed-loop seeds per arm of :data:`ARMS`, >= 0 (0: skip).
    seed : int
        Seed of the drawn plants (trial ``k`` uses ``seed + k``).
    factor_range : tuple of 2 floats
        Range of each coil's true factor relative to the model.
    max_latency : int
        Largest true latency drawn, frames (0-5).
    drift_speed : float
        Standard deviation of the drift at the centre per axis, m/s.
    protocol : CalibrationProtocol
        The calibration protocol.
    board : {"auto", "simavr", "standin"}
        Simulated board.
    speed : float
        Closed-loop reference speed, m/s.
    tolerance : float
        Target relative error of a factor.
    """

    n_trials: int = 20
    n_seeds: int = 20
    seed: int = 0
    factor_range: tuple[float, float] = (0.75, 1.1)
    max_latency: int = 3
    drift_speed: float = 4e-6
    protocol: CalibrationProtocol = field(default_factory=CalibrationProtocol)
    board: str = "auto"
    speed: float = 60e-6
    tolerance: float = 0.05

    def __post_init__(self) -> None:
        require_int("n_trials", self.n_trials, minimum=1)
        require_int("n_seeds", self.n_seeds, minimum=0)
        require_int("seed", self.seed, minimum=0)
        lo, hi = self.factor_range
        require(0 < lo < hi, "factor_range", self.factor_range, "0 < low < high")
        require_int("max_latency", self.max_latency, minimum=0, maximum=5)
        require_positive("drift_speed", self.drift_speed, allow_zero=True)
        require_positive("speed", self.speed)
        require(0 < self.tolerance < 1, "tolerance", self.tolerance, "in (0, 1)")

    @classmethod
    def for_mode(cls, quick: bool, n_trials: int = 20, n_seeds: int = 20) -> Params:
        """The notebook's sizes: ``quick`` = one trial of :data:`QUICK_PROTOCOL`, no
        closed loop (``n_trials``, ``n_seeds`` ignored); else the given sizes."""
        if quick:
            return cls(n_trials=1, n_seeds=0, protocol=QUICK_PROTOCOL)
        return cls(n_trials=n_trials, n_seeds=n_seeds)


@dataclass
class Result:
    """What :func:`run` measured (factors relative to nothing: absolute core factors).

    ``true``, ``fitted``, ``se``: (n_trials, 4); ``true_latency``, ``fitted_latency``,
    ``rig_time_s``: (n_trials,); ``verdicts``: list; ``example``: the first trial's fit;
    ``ise_mm2s`` and ``sse_um``: ``{arm: (n_seeds,)}`` per arm of :data:`ARMS` (a result
    without the oracle arm, e.g. built by hand, is reported without it), from the true
    positions; ``closed_loop_truth``: the plant of the closed-loop runs;
    ``source``: where the trials come from; ``record_check``: trial 0's re-run against a
    saved record (:func:`from_record`); ``record_path``: that record's file, as given.
    """

    params: Params
    true: NDArray[np.float64]
    fitted: NDArray[np.float64]
    se: NDArray[np.float64]
    true_latency: NDArray[np.int64]
    fitted_latency: NDArray[np.int64]
    rig_time_s: NDArray[np.float64]
    verdicts: list[str]
    example: PlantFit
    ise_mm2s: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    sse_um: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    closed_loop_truth: PlantCalibration | None = None
    outcomes: dict[str, list[str]] = field(default_factory=dict)
    source: str = "run here"
    record_check: dict[str, Any] | None = None
    record_path: str | None = None

    @property
    def rel_error(self) -> NDArray[np.float64]:
        """(fitted − true)/true, (n_trials, 4)."""
        return (self.fitted - self.true) / self.true

    @property
    def within_tolerance(self) -> NDArray[np.bool_]:
        """|rel_error| <= tolerance, (n_trials, 4)."""
        return np.abs(self.rel_error) <= self.params.tolerance

    @property
    def within_2se(self) -> NDArray[np.bool_]:
        """|fitted − true| <= 2 se, (n_trials, 4)."""
        return np.abs(self.fitted - self.true) <= 2 * self.se

    @property
    def z_scores(self) -> NDArray[np.float64]:
        """(fitted − true)/se, (n_trials, 4): standard normal if the σ are right."""
        return (self.fitted - self.true) / self.se

    @property
    def coil_ok_fraction(self) -> NDArray[np.float64]:
        """Per coil, the fraction of trials with its factor within tolerance and inside
        2σ, (4,) (the target: each ≥ 90 %; honest 2σ intervals cover about 95 %)."""
        return np.mean(self.within_tolerance & self.within_2se, axis=0)

    @property
    def trials_ok(self) -> NDArray[np.bool_]:
        """Trials where every coil is within tolerance and inside its 2σ interval."""
        return np.all(self.within_tolerance & self.within_2se, axis=1)


def draw_truth(params: Params, trial: int) -> PlantCalibration:
    """The unseen true plant of one trial (module docstring)."""
    rng = np.random.default_rng(params.seed + trial)
    cf = physical_core_factor()
    lo, hi = params.factor_range
    return PlantCalibration(
        core_factors=tuple(cf * rng.uniform(lo, hi, 4)),
        model_core_factor=cf,
        latency_frames=int(rng.integers(0, params.max_latency + 1)),
        drift_velocity=tuple(params.drift_speed * rng.standard_normal(2)),
        source={"drawn": f"trial {trial}, seed {params.seed + trial}"},
    )


def calibrate_sim(
    truth: PlantCalibration, protocol: CalibrationProtocol, *, seed: int, board: str, root: str
) -> tuple[PlantFit, float]:
    """Run the protocol on a lockstep simulated rig with ``truth``; fit it.

    Returns the fit and the run's rig time, s.
    """
    traj = protocol.reference()
    with SimRig(traj, truth=truth, board=board, seed=seed, **LOCKSTEP) as rig:
        meta = {
            "kind": KIND,
            "protocol": protocol.to_dict(),
            **rig.meta(),
            "model": {"core_factor": rig.settings["core_factor"]},
        }
        rec = Recorder(root, f"calibration-{seed}", meta)
        res = rig.build_loop(
            traj,
            ProtocolController(protocol),
            recorder=rec,
            config=calibration_loop_config(protocol),
            tracker=DetectionTracker(),
        ).run()
    _require_reached(res, f"calibration run (seed {seed})")
    ds = load(res.path)
    return fit_plant(ds), float(ds["t_s"][-1])


def closed_loop_run(
    truth: PlantCalibration,
    calibration: PlantCalibration | None,
    *,
    seed: int,
    speed: float,
    board: str,
    root: str,
) -> tuple[float, float, str]:
    """One A-NPID run on a straight reference; ISE (mm²·s, both axes) and SSE (µm) of the truth."""
    from magcarrier.planning.trajectory import Trajectory
    from magcarrier.rig.loop import LoopConfig
    from magcarrier.rig.session import rig_controller

    path = np.array(CLOSED_LOOP_PATH)
    traj = Trajectory.from_path(path, speed=speed)
    config = LoopConfig(settle_s=1.0, timeout_after_end_s=3.0)
    with SimRig(traj, truth=truth, board=board, seed=seed, **LOCKSTEP) as rig:
        rec = Recorder(root, f"loop-{seed}", rig.meta())
        res = rig.build_loop(
            traj, rig_controller("anpid"), recorder=rec, config=config, calibration=calibration
        ).run()
    ds = load(res.path)
    t = ds["t_s"]
    pos = ds.xy("truth")[:, None]
    ref = ds.xy("ref")[:, None]
    e = float(ise(t, ref, pos)[0].sum() * M2_TO_MM2)
    s = float(steady_state_error(t, pos, ref[-1], np.array([t[-1]]))[0] * M_TO_UM)
    return e, s, res.outcome


def closed_loop_path_length() -> float:
    """Length of :data:`CLOSED_LOOP_PATH`, m."""
    return float(np.linalg.norm(np.diff(np.array(CLOSED_LOOP_PATH), axis=0), axis=1).sum())


CLOSED_LOOP_TRUTH = PlantCalibration(
    core_factors=tuple(physical_core_factor() * np.array([0.78, 0.92, 0.8, 1.0])),
    model_core_factor=physical_core_factor(),
    latency_frames=2,
    drift_velocity=(4e-6, -3e-6),
    source={"role": "mismatched plant of the closed-loop comparison"},
)
"""The closed-loop comparison's plant: coils 8-22 % weaker than the model, two frames
of latency (the host assumes one), a few µm/s of drift."""


def _trial(params: Params, k: int) -> dict[str, Any]:
    """Trial ``k``: draw its plant, calibrate it in a temporary folder of its own."""
    truth = draw_truth(params, k)
    with tempfile.TemporaryDirectory() as root:
        fit, rig_time = calibrate_sim(
            truth, params.protocol, seed=params.seed + k, board=params.board, root=root
        )
    c = fit.calibration
    return {
        "true": truth.core_factors,
        "fitted": c.core_factors,
        "se": c.core_factors_se,
        "true_latency": truth.latency_frames,
        "fitted_latency": c.latency_frames,
        "rig_time_s": rig_time,
        "verdict": fit.verdict,
        "fit": fit,
    }


def _closed_loop_calibration(params: Params) -> PlantCalibration:
    """The calibration of :data:`CLOSED_LOOP_TRUTH` used by the calibrated arm."""
    with tempfile.TemporaryDirectory() as root:
        fit, _ = calibrate_sim(
            CLOSED_LOOP_TRUTH, params.protocol, seed=10_000, board=params.board, root=root
        )
    return fit.calibration


def _closed_loop(
    params: Params, calibration: PlantCalibration | None, seed: int
) -> tuple[float, float, str]:
    """One closed-loop run of the comparison, in a temporary folder of its own."""
    with tempfile.TemporaryDirectory() as root:
        return closed_loop_run(
            CLOSED_LOOP_TRUTH, calibration, seed=seed, speed=params.speed, board=params.board,
            root=root,
        )  # fmt: skip


ARMS = ("uncalibrated", "calibrated", "oracle")
"""The closed-loop arms, the same seeds in each: the host with the model's constants, with
the calibration of :data:`CLOSED_LOOP_TRUTH` (``rig run --calibration``), and with
:data:`CLOSED_LOOP_TRUTH` itself as its calibration (the oracle: the true coil factors and
latency; the host does not use the drift)."""


def run(
    params: Params,
    *,
    scheduler: str | None = None,
    n_workers: int | None = None,
    on_task: Callable[[str, int, Any], None] | None = None,
) -> Result:
    """Calibrate ``n_trials`` unseen plants, then compare closed-loop runs (module docstring).

    Every trial and closed-loop run is an independent task (its own seed, temporary
    folder and simulated board process); they run on dask.distributed
    (:func:`magcarrier.sweep.cluster.dask_client`) and the result is the same as a
    serial run's, whatever the workers or the order tasks finish in.

    Parameters
    ----------
    params : Params
    scheduler : str, optional
        ``None``: a local cluster of ``n_workers`` processes; a scheduler address;
        ``"serial"``: in this process. A study of a single task (the quick mode) always
        runs in this process (a cluster's start-up would cost more than the task).
    n_workers : int, optional
        Workers of the local cluster (default: the machine's cores).
    on_task : callable, optional
        Called as each task finishes with ``("trial", k, dict)`` or ``(arm, seed,
        (ise, sse, outcome))`` (progress, partial results of a long study).

    Returns
    -------
    Result
        With ``n_seeds``, every arm of :data:`ARMS` over seeds ``0..n_seeds-1``.
    """
    from magcarrier.sweep.cluster import SERIAL, dask_client

    n_tasks = params.n_trials + (1 + len(ARMS) * params.n_seeds if params.n_seeds else 0)
    seeds = range(params.n_seeds)
    note = on_task or (lambda kind, index, value: None)
    if scheduler == SERIAL or n_tasks == 1:
        trials = []
        for k in range(params.n_trials):
            trials.append(_trial(params, k))
            note("trial", k, trials[-1])
        loops: dict[str, list[tuple[float, float, str]]] = {a: [] for a in ARMS}
        if params.n_seeds:
            cal = _closed_loop_calibration(params)
            for arm, c in zip(ARMS, (None, cal, CLOSED_LOOP_TRUTH), strict=True):
                for s in seeds:
                    loops[arm].append(_closed_loop(params, c, s))
                    note(arm, s, loops[arm][-1])
    else:
        from dask.distributed import as_completed

        with dask_client(scheduler, n_workers) as client:
            p = client.scatter(params, broadcast=True)
            # trials first (higher priority), then the closed-loop runs
            trial_f = [
                client.submit(_trial, p, k, pure=False, priority=10) for k in range(params.n_trials)
            ]
            futs: dict[str, list[Any]] = {a: [] for a in ARMS}
            if params.n_seeds:
                cal_f = client.submit(_closed_loop_calibration, p, pure=False, priority=5)
                futs = {
                    arm: [client.submit(_closed_loop, p, c, s, pure=False) for s in seeds]
                    for arm, c in zip(ARMS, (None, cal_f, CLOSED_LOOP_TRUTH), strict=True)
                }
            which = {f: ("trial", k) for k, f in enumerate(trial_f)}
            which.update({f: (arm, s) for arm, fs in futs.items() for s, f in enumerate(fs)})
            for fut in as_completed(list(which)):
                note(*which[fut], fut.result())
            trials = client.gather(trial_f)
            loops = {arm: client.gather(f) for arm, f in futs.items()}
    return Result(
        params=params,
        true=np.array([t["true"] for t in trials]),
        fitted=np.array([t["fitted"] for t in trials]),
        se=np.array([t["se"] for t in trials]),
        true_latency=np.array([t["true_latency"] for t in trials]),
        fitted_latency=np.array([t["fitted_latency"] for t in trials]),
        rig_time_s=np.array([t["rig_time_s"] for t in trials]),
        verdicts=[t["verdict"] for t in trials],
        example=trials[0]["fit"],
        ise_mm2s={a: np.array([r[0] for r in loops[a]]) for a in loops},
        sse_um={a: np.array([r[1] for r in loops[a]]) for a in loops},
        closed_loop_truth=CLOSED_LOOP_TRUTH if params.n_seeds else None,
        outcomes={a: [r[2] for r in loops[a]] for a in loops},
    )


RECORD_VERSION = 2
"""Version of :func:`to_record`'s layout (2: the closed loop has the oracle arm; a
version-1 record, without it, is refused and the study is run again)."""


def params_record(params: Params) -> dict[str, Any]:
    """``params`` as JSON-able values (what a record is checked against).

    Parameters
    ----------
    params : Params

    Returns
    -------
    dict
        Every field of ``params`` but ``board`` (a record's numbers do not depend on
        the simulated board), tuples as lists and the protocol as
        :meth:`CalibrationProtocol.to_dict`.
    """
    return {
        "n_trials": params.n_trials,
        "n_seeds": params.n_seeds,
        "seed": params.seed,
        "factor_range": list(params.factor_range),
        "max_latency": params.max_latency,
        "drift_speed": params.drift_speed,
        "protocol": params.protocol.to_dict(),
        "speed": params.speed,
        "tolerance": params.tolerance,
    }


def to_record(result: Result, **extra: Any) -> dict[str, Any]:
    """The per-trial and per-seed results as JSON-able lists (what the benchmark saves in
    ``results.json`` for the notebook, :func:`from_record`).

    Parameters
    ----------
    result : Result
    **extra
        JSON-able values stored at the record's top level too (e.g. ``saved_by``, shown
        in :func:`from_record`'s ``source``; the benchmark's ``wall_s``).

    Returns
    -------
    dict
        ``version`` (:data:`RECORD_VERSION`), ``params`` (:func:`params_record`),
        ``board``, ``trials`` (``true``, ``fitted``, ``se``: n_trials lists of 4;
        ``true_latency``, ``fitted_latency``: frames; ``rig_time_s``; ``verdicts``) and
        ``closed_loop`` (``ise_mm2s``, ``sse_um``, ``outcomes``: per arm of the result,
        n_seeds values), then ``extra``.
    """
    r = result
    return {
        "version": RECORD_VERSION,
        "params": params_record(r.params),
        "board": r.params.board,
        "trials": {
            "true": r.true.tolist(),
            "fitted": r.fitted.tolist(),
            "se": r.se.tolist(),
            "true_latency": r.true_latency.tolist(),
            "fitted_latency": r.fitted_latency.tolist(),
            "rig_time_s": r.rig_time_s.tolist(),
            "verdicts": list(r.verdicts),
        },
        "closed_loop": {
            "ise_mm2s": {k: v.tolist() for k, v in r.ise_mm2s.items()},
            "sse_um": {k: v.tolist() for k, v in r.sse_um.items()},
            "outcomes": {k: list(v) for k, v in r.outcomes.items()},
        },
        **extra,
    }


def from_record(params: Params, record: dict[str, Any], path: str | None = None) -> Result:
    """A :class:`Result` from a saved record, with trial 0 re-run here.

    Trial 0 is calibrated again in this process (its fit is the figure's residual
    example) and compared with the record's trial 0: the result's
    ``record_check`` holds the largest relative difference of the fitted factors and
    whether the latency agrees (a lockstep run is deterministic, so both should match).

    Parameters
    ----------
    params : Params
        The study's parameters; the record must have been made with them
        (:func:`params_record`; the board may differ).
    record : dict
        A :func:`to_record` dict (as read back from JSON).
    path : str, optional
        The file the record was read from, as the report should name it
        (``record_path`` of the result; None: not named).

    Returns
    -------
    Result
        The record's trials and closed-loop seeds, ``example`` = trial 0's re-run fit,
        ``record_check`` = ``{"max_rel_diff": float, "latency_equal": bool}``.

    Raises
    ------
    ValueError
        If the record's version or parameters differ from ``params`` (the record is
        then of another study: re-run the benchmark), or a closed-loop arm of
        :data:`ARMS` does not hold ``n_seeds`` values of each metric and outcome.
    """
    if record.get("version") != RECORD_VERSION:
        raise ValueError(
            f"calibration record version {record.get('version')!r}, expected {RECORD_VERSION}"
        )
    want = params_record(params)
    if record.get("params") != want:
        diff = sorted(k for k in want if record.get("params", {}).get(k) != want[k])
        raise ValueError(f"calibration record was made with other parameters: {', '.join(diff)}")
    tr, cl = record["trials"], record["closed_loop"]
    if params.n_seeds:
        for arm in ARMS:
            for key in ("ise_mm2s", "sse_um", "outcomes"):
                values = cl.get(key) if isinstance(cl, dict) else None
                values = values.get(arm) if isinstance(values, dict) else None
                n = len(values) if isinstance(values, list) else 0
                if n != params.n_seeds:
                    raise ValueError(
                        f"calibration record's closed-loop arm {arm!r} has {n} {key} values, "
                        f"expected n_seeds = {params.n_seeds}"
                    )
    first = _trial(params, 0)
    fitted = np.array(tr["fitted"], dtype=float)
    check = {
        "max_rel_diff": float(np.max(np.abs(np.asarray(first["fitted"]) / fitted[0] - 1))),
        "latency_equal": int(first["fitted_latency"]) == int(tr["fitted_latency"][0]),
    }
    return Result(
        params=params,
        true=np.array(tr["true"], dtype=float),
        fitted=fitted,
        se=np.array(tr["se"], dtype=float),
        true_latency=np.array(tr["true_latency"], dtype=np.int64),
        fitted_latency=np.array(tr["fitted_latency"], dtype=np.int64),
        rig_time_s=np.array(tr["rig_time_s"], dtype=float),
        verdicts=list(tr["verdicts"]),
        example=first["fit"],
        ise_mm2s={k: np.array(v, dtype=float) for k, v in cl["ise_mm2s"].items()},
        sse_um={k: np.array(v, dtype=float) for k, v in cl["sse_um"].items()},
        closed_loop_truth=CLOSED_LOOP_TRUTH if params.n_seeds else None,
        outcomes={k: list(v) for k, v in cl["outcomes"].items()},
        source=f"saved record ({record.get('saved_by', 'benchmark')})",
        record_check=check,
        record_path=path,
    )


BENCH_RESULTS = "figures/bench/results.json"
"""Where ``make bench`` saves its results (relative to the source checkout)."""


def bench_record(path: str | Path | None = None) -> dict[str, Any] | None:
    """The calibration study's record saved by the benchmark, or None if there is none.

    Parameters
    ----------
    path : path, optional
        A ``results.json`` of ``python -m tests.bench``; default :data:`BENCH_RESULTS`
        in the source checkout (None when the package is installed, not checked out).
    """
    from magcarrier.resources import source_root

    if path is None:
        root = source_root()
        if root is None:
            return None
        path = root / BENCH_RESULTS
    path = Path(path)
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    record = data.get("benchmarks", {}).get("calibration", {}).get("record")
    return record if isinstance(record, dict) else None


def obtain(params: Params, record: str | Path | None = "bench", **run_kw: Any) -> Result:
    """The study's result: from the benchmark's saved record when it is of ``params``,
    else run here (:func:`run` with ``run_kw``).

    The full study (20 trials, 3 × 20 closed-loop runs) takes longer than a notebook's
    budget, so the notebook reads the per-trial and per-seed results ``make bench``
    saved and re-runs trial 0 (:func:`from_record`). The result's ``source`` says which.

    Parameters
    ----------
    params : Params
    record : {"bench"} or path or None
        ``"bench"``: :func:`bench_record`'s default file; a path: that ``results.json``;
        None: always run here.
    **run_kw
        Keyword arguments of :func:`run` (``scheduler``, ``n_workers``, ``on_task``),
        used only when the study is run here.

    Returns
    -------
    Result
        :func:`from_record`'s (``record_path``: :data:`BENCH_RESULTS` or the given path)
        or :func:`run`'s; ``source`` says which, and why it was run here.
    """
    rec = None
    if record is not None:
        rec = bench_record(None if record == "bench" else record)
    why = "no saved record" if record is not None else "asked to run here"
    if rec is not None:
        try:
            return from_record(params, rec, BENCH_RESULTS if record == "bench" else str(record))
        except ValueError as exc:
            why = f"the saved record does not apply: {exc}"
    res = run(params, **run_kw)
    res.source = f"run here ({why})"
    return res


def _rel_change(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-pair relative change (b − a)/a, %: the statistic of :func:`_paired`."""
    return (b - a) / a * 100


def _paired(a: NDArray[np.float64], b: NDArray[np.float64]) -> tuple[float, float, float]:
    """Mean relative change (b − a)/a in % with its 95 % Student-t interval over the pairs
    (:func:`magcarrier.sweep.summary.mean_ci`: ``(mean, lo, hi)``, NaN interval for < 2)."""
    from magcarrier.sweep.summary import mean_ci

    return mean_ci(_rel_change(a, b))


def summary(result: Result) -> dict[str, Any]:
    """The headline numbers (also what the benchmark reports).

    Parameters
    ----------
    result : Result

    Returns
    -------
    dict
        Fractions in [0, 1] (``coil_ok_fraction_min``, ``trials_ok_fraction``,
        ``within_tolerance_fraction``, ``within_2se_fraction``,
        ``latency_exact_fraction``), ``max_abs_rel_error`` (a fraction),
        ``rig_time_max_s`` and ``protocol_duration_s`` (s), ``per_coil`` (per coil label:
        error percentiles in %, fractions), ``median_abs_error_pct``,
        ``p90_abs_error_pct``, the normalised errors' ``z_mean``, ``z_std``,
        ``z_abs_max``, ``source``, ``record_check`` if any, and with closed-loop seeds
        ``ise_change_pct`` / ``sse_change_pct`` (mean paired relative change, %) with
        ``*_change_ci95_pct`` ([lo, hi], %), the arms' means (mm²·s, µm) and
        ``closed_loop_seeds``; with the oracle arm also, per metric, the oracle's change
        ``*_oracle_change_pct`` (with ``*_oracle_change_ci95_pct``), its mean
        ``*_oracle_mean``, the calibrated arm against the oracle
        ``*_calibrated_vs_oracle_pct`` (with ``*_calibrated_vs_oracle_ci95_pct``) and
        ``*_share_of_oracle`` (:func:`share_of_oracle`, None unless the oracle's change
        is resolved, its change of the means has the same sign, and every run is finite)
        with ``*_share_of_oracle_ci95`` ([lo, hi]).
    """
    r = result
    out: dict[str, Any] = {
        "trials": int(r.true.shape[0]),
        "coil_ok_fraction_min": float(r.coil_ok_fraction.min()),
        "trials_ok_fraction": float(r.trials_ok.mean()),
        "within_tolerance_fraction": float(r.within_tolerance.mean()),
        "within_2se_fraction": float(r.within_2se.mean()),
        "max_abs_rel_error": float(np.abs(r.rel_error).max()),
        "latency_exact_fraction": float(np.mean(r.true_latency == r.fitted_latency)),
        "rig_time_max_s": float(r.rig_time_s.max()),
        "protocol_duration_s": r.params.protocol.duration_s,
        "source": r.source,
    }
    abs_pct = np.abs(r.rel_error) * 100
    z = r.z_scores
    out["per_coil"] = {
        lab: {
            "median_abs_error_pct": float(np.median(abs_pct[:, k])),
            "max_abs_error_pct": float(abs_pct[:, k].max()),
            "within_tolerance_fraction": float(r.within_tolerance[:, k].mean()),
            "within_2se_fraction": float(r.within_2se[:, k].mean()),
            "ok_fraction": float(r.coil_ok_fraction[k]),
        }
        for k, lab in enumerate(COIL_LABELS)
    }
    out["median_abs_error_pct"] = float(np.median(abs_pct))
    out["p90_abs_error_pct"] = float(np.percentile(abs_pct, 90))
    out["z_mean"] = float(z.mean())
    out["z_std"] = float(z.std(ddof=1)) if z.size > 1 else float("nan")
    out["z_abs_max"] = float(np.abs(z).max())
    if r.record_check is not None:
        out["record_check"] = dict(r.record_check)
    if _has_arm(r, "calibrated") and _has_arm(r, "uncalibrated"):
        for name, d in (("ise", r.ise_mm2s), ("sse", r.sse_um)):
            m, lo, hi = _paired(d["uncalibrated"], d["calibrated"])
            out[f"{name}_change_pct"] = m
            out[f"{name}_change_ci95_pct"] = [lo, hi]
            out[f"{name}_uncalibrated_mean"] = float(d["uncalibrated"].mean())
            out[f"{name}_calibrated_mean"] = float(d["calibrated"].mean())
            if not _has_arm(r, "oracle"):
                continue
            m, lo, hi = _paired(d["uncalibrated"], d["oracle"])
            out[f"{name}_oracle_change_pct"] = m
            out[f"{name}_oracle_change_ci95_pct"] = [lo, hi]
            out[f"{name}_oracle_mean"] = float(d["oracle"].mean())
            m, lo, hi = _paired(d["oracle"], d["calibrated"])
            out[f"{name}_calibrated_vs_oracle_pct"] = m
            out[f"{name}_calibrated_vs_oracle_ci95_pct"] = [lo, hi]
            # a share only of a change the oracle resolves, and whose change of the means has
            # the same sign as its mean per-seed change (the two statistics can disagree)
            verdict = _verdict(out, f"{name}_oracle")
            gap = float(d["uncalibrated"].mean() - d["oracle"].mean())
            agree = (verdict == "lowers" and gap > 0) or (verdict == "raises" and gap < 0)
            finite = all(np.isfinite(d[a]).all() for a in ARMS)
            share = share_of_oracle(d) if agree and finite else (None, None, None)
            share = [v if v is not None and np.isfinite(v) else None for v in share]
            out[f"{name}_share_of_oracle"] = share[0]
            out[f"{name}_share_of_oracle_ci95"] = share[1:]
        out["closed_loop_seeds"] = int(r.ise_mm2s["calibrated"].size)
    return out


def _has_arm(result: Result, arm: str) -> bool:
    """Whether ``result`` holds closed-loop seeds of ``arm``."""
    d = result.ise_mm2s.get(arm)
    return d is not None and d.size > 0


SHARE_RESAMPLES = 9999
"""Bootstrap resamples of :func:`share_of_oracle`'s interval."""


def share_of_oracle(d: dict[str, NDArray[np.float64]]) -> tuple[float, float, float]:
    """The part of the oracle's change the calibration makes, with a 95 % interval.

    ``(mean(uncalibrated) − mean(calibrated)) / (mean(uncalibrated) − mean(oracle))``:
    1 when the calibration does as well as knowing the plant, 0 when it does nothing.
    The interval is scipy's paired BCa bootstrap over the seeds (resampled together,
    :data:`SHARE_RESAMPLES` resamples, a fixed seed: the same data give the same interval).

    Parameters
    ----------
    d : dict
        ``{"uncalibrated", "calibrated", "oracle"}``: per-seed values, (n_seeds,) each,
        n_seeds >= 2, the same seed at the same index.

    Returns
    -------
    tuple of 3 floats
        ``(share, lo, hi)``, fractions (NaN interval if the bootstrap cannot form one).

    Raises
    ------
    ValueError
        If an arm is missing, the arms' counts differ or are < 2, a value is not finite, or
        the uncalibrated and oracle means are equal (no change to take a share of).
    """
    missing = [a for a in ("uncalibrated", "calibrated", "oracle") if a not in d]
    require(not missing, "d", sorted(d), "the arms uncalibrated, calibrated and oracle")
    arms = (
        np.asarray(d["uncalibrated"], dtype=float),
        np.asarray(d["calibrated"], dtype=float),
        np.asarray(d["oracle"], dtype=float),
    )
    n = arms[0].size
    require(n >= 2 and all(a.size == n for a in arms), "d (seeds per arm)",
            [a.size for a in arms], "the three arms' equal counts, >= 2")  # fmt: skip
    for name, a in zip(("uncalibrated", "calibrated", "oracle"), arms, strict=True):
        require(bool(np.isfinite(a).all()), f"d[{name!r}]", a.tolist(), "finite values")
    require(arms[0].mean() != arms[2].mean(), "d (means)", float(arms[0].mean()),
            "an oracle mean different from the uncalibrated mean")  # fmt: skip

    def share(u: NDArray[np.float64], c: NDArray[np.float64], o: NDArray[np.float64],
              axis: int = -1) -> NDArray[np.float64]:  # fmt: skip
        mu = u.mean(axis=axis)
        return (mu - c.mean(axis=axis)) / (mu - o.mean(axis=axis))

    point = float(share(*arms))
    with np.errstate(divide="ignore", invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)  # NaN: said so
        ci = stats.bootstrap(
            arms, share, paired=True, vectorized=True, n_resamples=SHARE_RESAMPLES,
            method="BCa", rng=np.random.default_rng(0),
        ).confidence_interval  # fmt: skip
    return point, float(ci.low), float(ci.high)


def section(result: Result) -> tuple[list[Row], str]:
    """Report rows and notes (every number from ``result``)."""
    s = summary(result)
    p = result.params
    tol = f"{p.tolerance * 100:g} %"
    rows = [
        Row("issue 14", f"trials with the coil's factor within {tol} and inside 2σ (worst coil)",
            f"≥ {COIL_TARGET_FRACTION:.0%}", f"{s['coil_ok_fraction_min']:.0%}", "",
            f"{s['trials']} unseen plants; exact 2σ intervals, the coils independent, pass "
            f"this with probability {worst_coil_pass_probability(s['trials']):.0%} at "
            f"{s['trials']} trials"),
        Row("issue 14", f"trials with all four coils within {tol} and inside 2σ", None,
            f"{s['trials_ok_fraction']:.0%}", "",
            f"≈ {ALL_FOUR_2SE_COVERAGE:.0%} expected from exact 2σ intervals alone "
            f"((2Φ(2) − 1)⁴; the {tol} condition can only lower it)"),
        Row("issue 14", "largest |fitted − true| / true", None,
            f"{s['max_abs_rel_error'] * 100:.2f}", "%", ""),
        Row("issue 14", "coil factors inside their 2σ interval",
            f"≈ {TWO_SE_COVERAGE * 100:.0f} %", f"{s['within_2se_fraction']:.0%}", "",
            "all coils of all trials"),
        Row("issue 14", "latency exact", "100 %", f"{s['latency_exact_fraction']:.0%}", "",
            f"true latency 0-{p.max_latency} frames"),
        Row("issue 14", "calibration run, rig time", "≤ 90", f"{s['rig_time_max_s']:.1f}", "s",
            f"{p.protocol.n_pulses} pulses"),
    ]  # fmt: skip
    notes = [
        f"{s['trials']} simulated rigs with unseen true plants (coil factors "
        f"{p.factor_range[0]:.2f}-{p.factor_range[1]:.2f} × the model's {physical_core_factor():.3g}, "
        f"latency 0-{p.max_latency} frames, drift σ {p.drift_speed * 1e6:.1f} µm/s, meniscus and "
        f"Brownian motion on), lockstep: for the worst coil {s['coil_ok_fraction_min']:.0%} of the "
        f"trials have its factor within {p.tolerance:.0%} and inside its 2σ interval "
        f"({s['trials_ok_fraction']:.0%} of the trials for all four at once); the largest error is "
        f"{s['max_abs_rel_error'] * 100:.2f} %; the latency is exact in "
        f"{s['latency_exact_fraction']:.0%}; a calibration run takes {s['rig_time_max_s']:.1f} s "
        "of rig time."
    ]
    pc = s["per_coil"]
    coils = "; ".join(
        f"{lab} {v['median_abs_error_pct']:.2g} / {v['max_abs_error_pct']:.2g} % "
        f"({v['within_2se_fraction']:.0%} inside 2σ)"
        for lab, v in pc.items()
    )
    n_in = int(result.within_tolerance.sum())
    notes.append(
        f"Factor errors over the {s['trials']} trials, per coil, median / largest |fitted − true| "
        f"/ true: {coils}; {n_in} of {result.within_tolerance.size} coil factors are within "
        f"{p.tolerance:.0%} (median of all {s['median_abs_error_pct']:.2g} %, 90th percentile "
        f"{s['p90_abs_error_pct']:.2g} %). The normalised errors (fitted − true)/σ have mean "
        f"{s['z_mean']:+.2f} and standard deviation {s['z_std']:.2f} (largest |z| "
        f"{s['z_abs_max']:.2f}); honest standard errors give 0 and 1"
        + (
            ", so the fit's σ are too small by about that factor: its 2σ intervals hold "
            f"{s['within_2se_fraction']:.0%} of the true factors (exact ones "
            f"{TWO_SE_COVERAGE:.0%})."
            if s["z_std"] > 1.5
            else "."
        )
    )
    if result.record_check is not None:
        chk = result.record_check
        same = chk["latency_equal"] and chk["max_rel_diff"] <= REPRODUCE_RTOL
        where = f"`{result.record_path}`" if result.record_path else "a saved record"
        notes.append(
            f"Trials and closed-loop seeds: {result.source}, read from {where}; "
            f"trial 0 re-run here {'reproduces' if same else 'differs from'} "
            f"it (fitted factors agree to a relative {chk['max_rel_diff']:.1g}, latency "
            f"{'equal' if chk['latency_equal'] else 'different'}); the figure's residuals are "
            "that re-run's."
        )
    else:
        notes.append(f"Trials and closed-loop seeds: {result.source}.")
    if "ise_change_pct" in s:
        rows += _change_rows(s, "change", "calibrated vs not")
        notes.append(
            f"Closed loop on a mismatched plant ({s['closed_loop_seeds']} seeds per arm, A-NPID, "
            f"straight {closed_loop_path_length() * 1e3:.2f} mm reference at "
            f"{p.speed * 1e6:.0f} µm/s): mean ISE "
            f"{s['ise_uncalibrated_mean']:#.3g} → {s['ise_calibrated_mean']:#.3g} mm²·s "
            f"(mean per-seed change {_change(s, 'ise_change')}), mean SSE "
            f"{s['sse_uncalibrated_mean']:#.3g} → {s['sse_calibrated_mean']:#.3g} µm "
            f"({_change(s, 'sse_change')}): "
            f"the calibration {_verdict(s, 'ise')} ISE and {_verdict(s, 'sse')} SSE "
            f"(paired seeds; run outcomes {_outcomes(result)})."
            + "".join(
                _why_unresolved(d, label)
                for name, label, d in (
                    ("ise", "ISE", result.ise_mm2s),
                    ("sse", "SSE", result.sse_um),
                )
                if _verdict(s, name) == NOT_RESOLVED
            )
        )
        if "ise_oracle_change_pct" in s:
            rows += _change_rows(
                s, "oracle_change", "oracle (true plant) vs not",
                "; the host given the true plant: a reference, not a target",
            )  # fmt: skip
            notes.append(_oracle_note(s))
    else:
        notes.append("Closed-loop comparison not run in this mode (n_seeds = 0).")
    return rows, "\n\n".join(notes)


def _change_rows(s: dict[str, Any], key: str, what: str, note: str = "") -> list[Row]:
    """One report row per metric (ISE, SSE) of the paired change ``s[metric_key_pct]``
    with its interval and the seed count, ``note`` appended."""
    rows = []
    for name, label in (("ise", "ISE"), ("sse", "SSE")):
        lo, hi = s[f"{name}_{key}_ci95_pct"]
        rows.append(
            Row("issue 14", f"closed loop {label}, {what}", None, f"{s[f'{name}_{key}_pct']:+.1f}",
                "%", f"95 % CI [{lo:+.1f}, {hi:+.1f}] %, {s['closed_loop_seeds']} seeds{note}")
        )  # fmt: skip
    return rows


def _change(s: dict[str, Any], key: str) -> str:
    """``"+1.0 %, 95 % CI -2.0 to +4.0 %"`` of ``s[key + "_pct"]`` and its interval."""
    lo, hi = s[f"{key}_ci95_pct"]
    return f"{s[f'{key}_pct']:+.1f} %, 95 % CI {lo:+.1f} to {hi:+.1f} %"


def _oracle_note(s: dict[str, Any]) -> str:
    """The oracle arm's paragraph (:func:`summary`'s oracle keys): what knowing the plant
    changes, how near the calibration comes, and, per metric the calibration does not
    resolve, whether knowing the plant resolves it (changes are mean per-seed relative
    changes, :func:`_paired`; the share is of the arms' means, :func:`share_of_oracle`)."""
    n = s["closed_loop_seeds"]
    text = (
        "With the true plant itself as the host's calibration (the oracle arm: the "
        "calibration's target, the true coil factors and latency, over the same seeds): mean "
        f"ISE {s['ise_uncalibrated_mean']:#.3g} → {s['ise_oracle_mean']:#.3g} mm²·s (mean "
        f"per-seed change {_change(s, 'ise_oracle_change')}), mean SSE "
        f"{s['sse_uncalibrated_mean']:#.3g} → {s['sse_oracle_mean']:#.3g} µm "
        f"({_change(s, 'sse_oracle_change')})"
    )
    if n < 2:
        return text + f". With {n} seed there is no interval: nothing is resolved."
    text += (
        f": knowing the plant {_verdict(s, 'ise_oracle')} ISE and {_verdict(s, 'sse_oracle')} "
        "SSE. The calibrated arm against the oracle, mean per-seed change: ISE "
        f"{_change(s, 'ise_calibrated_vs_oracle')}, SSE {_change(s, 'sse_calibrated_vs_oracle')}."
    )
    for name, label in (("ise", "ISE"), ("sse", "SSE")):
        share, (lo, hi) = s[f"{name}_share_of_oracle"], s[f"{name}_share_of_oracle_ci95"]
        if share is not None:
            text += (
                f" The calibration makes {share * 100:.0f} % of the oracle's change of the "
                f"mean {label}"
                + (
                    f" (95 % bootstrap interval {lo * 100:.0f} to {hi * 100:.0f} %, seeds "
                    "resampled in pairs)."
                    if lo is not None and hi is not None
                    else " (no bootstrap interval could be formed)."
                )
            )
        if _verdict(s, name) != NOT_RESOLVED:
            continue
        oracle = _verdict(s, f"{name}_oracle")
        if oracle == NOT_RESOLVED:
            lo, hi = s[f"{name}_oracle_change_ci95_pct"]
            text += (
                f" Knowing the plant exactly does not resolve a change of {label} either at {n} "
                f"seeds (for the true plant, mean per-seed changes beyond {lo:+.1f} to "
                f"{hi:+.1f} % are excluded at 95 %; smaller ones are not resolved): the "
                f"calibration is not shown to miss a change of {label} that knowing the plant "
                "would make."
            )
            continue
        vs = _verdict_of(*s[f"{name}_calibrated_vs_oracle_ci95_pct"])
        text += (
            f" While knowing the plant {oracle} {label}, the calibration does not resolve a change"
            + (
                f", and its difference from the oracle is not resolved either "
                f"({_change(s, f'{name}_calibrated_vs_oracle')}): these seeds do not tell whether "
                "the calibration falls short of its target there."
                if vs == NOT_RESOLVED
                else f", and the calibrated arm's {label} differs from the oracle's "
                f"({_change(s, f'{name}_calibrated_vs_oracle')}): what the calibration leaves "
                f"different from the true plant shows in {label}."
            )
        )
    return text


NOT_RESOLVED = "does not change significantly"
""":func:`_verdict` of a paired change whose 95 % interval holds 0."""


def _verdict(s: dict[str, Any], name: str) -> str:
    """What the 95 % interval ``s[name + "_change_ci95_pct"]`` of a paired change says."""
    return _verdict_of(*s[f"{name}_change_ci95_pct"])


def _verdict_of(lo: float, hi: float) -> str:
    """``"lowers"`` / ``"raises"`` when the interval [lo, hi] excludes 0, else
    :data:`NOT_RESOLVED` (also for a NaN interval)."""
    if hi < 0:
        return "lowers"
    if lo > 0:
        return "raises"
    return NOT_RESOLVED


def _why_unresolved(d: dict[str, NDArray[np.float64]], label: str) -> str:
    """Why a paired change is not resolved, from the arms ``d`` (``uncalibrated``,
    ``calibrated``, per seed): the per-seed relative changes (the statistic of the verdict,
    :func:`_rel_change`, %) spread against their mean, and the seeds a 95 % interval that
    narrow would need."""
    rel = _rel_change(d["uncalibrated"], d["calibrated"])
    n = rel.size
    if n < 2:
        return ""
    mean, sd = float(rel.mean()), float(rel.std(ddof=1))
    out = (
        f" Per seed, the {label} change ranges from {rel.min():+.3g} to {rel.max():+.3g} % "
        f"(standard deviation {sd:.3g} %, mean {mean:+.3g} %)"
    )
    if sd > 0 and abs(mean) > 1e-9 * sd:  # a mean at rounding level is 0
        need = int(np.ceil((stats.norm.ppf(0.975) * sd / abs(mean)) ** 2))
        out += (
            f": the seed-to-seed spread is {sd / abs(mean):.2g}× the mean change, and a 95 % "
            f"interval would exclude 0 for a change of that size only with about {need} "
            f"seeds (here {n})."
        )
    else:
        out += "."
    return out


def _outcomes(result: Result) -> str:
    """``"uncalibrated 20 completed, calibrated 20 completed"``-like counts."""
    parts = []
    for arm, out in result.outcomes.items():
        vals, counts = np.unique(np.asarray(out, dtype=str), return_counts=True)
        parts.append(f"{arm} " + ", ".join(f"{c} {v}" for v, c in zip(vals, counts, strict=True)))
    return "; ".join(parts)


def tables(result: Result) -> dict[str, dict[str, Any]]:
    """Per-trial, per-coil table."""
    r = result
    n = r.true.shape[0]
    cols: dict[str, Any] = {"trial": np.arange(n)}
    for k, lab in enumerate(COIL_LABELS):
        cols[f"true_{lab}"] = r.true[:, k]
        cols[f"fitted_{lab}"] = r.fitted[:, k]
        cols[f"se_{lab}"] = r.se[:, k]
    cols["true_latency_frames"] = r.true_latency
    cols["fitted_latency_frames"] = r.fitted_latency
    cols["rig_time_s"] = r.rig_time_s
    cols["verdict"] = np.asarray(r.verdicts, dtype=str)
    pc = summary(r)["per_coil"]
    out = {
        "rig_calibration_trials": cols,
        "rig_calibration_coils": {
            "coil": list(pc),
            **{key: np.array([v[key] for v in pc.values()]) for key in next(iter(pc.values()))},
            "z_mean": r.z_scores.mean(axis=0),
            "z_std": r.z_scores.std(axis=0, ddof=1) if n > 1 else np.full(4, np.nan),
        },
    }
    if _has_arm(r, "calibrated") and _has_arm(r, "uncalibrated"):
        out["rig_calibration_closed_loop"] = {
            "seed": np.arange(r.ise_mm2s["calibrated"].size),
            "ise_uncalibrated_mm2s": r.ise_mm2s["uncalibrated"],
            "ise_calibrated_mm2s": r.ise_mm2s["calibrated"],
            "sse_uncalibrated_um": r.sse_um["uncalibrated"],
            "sse_calibrated_um": r.sse_um["calibrated"],
        }
        if _has_arm(r, "oracle"):
            out["rig_calibration_closed_loop"] |= {
                "ise_oracle_mm2s": r.ise_mm2s["oracle"],
                "sse_oracle_um": r.sse_um["oracle"],
            }
    return out


def figures(result: Result) -> dict[str, Figure]:
    """Fitted vs true factors over the trials, and one trial's residuals."""
    from magcarrier.plotting.rig_calibration import plot_rig_calibration

    r = result
    return {
        "rig_calibration": plot_rig_calibration(
            r.true,
            r.fitted,
            r.se,
            r.example,
            r.params.tolerance,
            closed_loop={
                f"{label}, {arm}": (d["uncalibrated"], d[arm])
                for label, d in (("ISE", r.ise_mm2s), ("SSE", r.sse_um))
                for arm in ARMS[1:]
                if _has_arm(r, arm)
            },
        )
    }
