"""Rig calibration: does ``rig calibrate`` find a plant it has never seen?

Each trial draws an unseen true plant for the simulated rig
(:class:`~magcarrier.rig.boards.simulated_rig.SimRigOptions` ``truth``): each coil's effective
core factor uniformly in ``factor_range`` × the model's (so the four differ), a
camera latency of 0-``max_latency`` frames and a drift of ``drift_speed`` scale;
the wall meniscus and Brownian motion stay on (not modelled by the truth: the fit's
affine drift has to absorb the meniscus). The calibration protocol
(:mod:`magcarrier.rig.calibration.calibration_protocol`) runs through the ordinary loop on a
lockstep simulated rig (results do not depend on machine load) and
:func:`magcarrier.rig.calibration.plant_fit.fit_plant` fits the dataset. Targets: each factor
within 5 % and inside its 2σ interval in ≥ 90 % of trials, the latency exact, the
protocol ≤ 90 s of rig time.

Then the closed-loop benefit, paired over plant draws: closed-loop run ``s``
(``s = 0 .. n_seeds − 1``, so ``n_seeds <= n_trials``) runs on trial ``s``'s own unseen
plant (:func:`draw_truth` ``(params, s)``) with noise seed ``s``: a straight reference with
the rig's A-NPID, in three arms on that same plant and seed (:data:`ARMS`): without a
calibration, with trial ``s``'s own fitted calibration (``rig run --calibration``), and
with trial ``s``'s true plant itself as the calibration (the *oracle*: the calibration's
target, the true coil factors and latency, so a change the calibration misses can be told
apart from one that knowing the plant exactly does not make either). The arms are
compared by the ISE and steady-state error of the *true* positions: per draw, the relative
change against the uncalibrated arm, and over the draws its mean with a 95 % Student-t
interval (:func:`~magcarrier.analysis.statistics.paired_change`). The interval is over
what a user varies, the plant (its coil factors, latency and drift) together with the
noise, not over noise seeds on one plant; an interval of zero width (every draw the same
change) is marked as such (:func:`summary`'s ``*_degenerate``), not taken as evidence.
The closed-loop runs reuse the trials' fits: no calibration is run for them.

The per-trial and per-draw results of a full study (longer than a notebook's budget) are
saved by ``make bench`` as a record that the notebook reads back
(:mod:`magcarrier.experiments.rig_calibration_record`; its ``obtain`` is also reached here,
as ``rig_calibration.obtain``). The runs on the simulated rig are
:mod:`magcarrier.rig.boards.calibration_trials`'s (re-exported here); the report's rows,
sentences and figure are :mod:`magcarrier.reporting.sections.rig_calibration`'s.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from magcarrier.analysis.statistics import (
    UNRESOLVED,
    change_verdict,
    paired_change,
    rel_change,
    share_of_oracle,
    zero_spread,
)
from magcarrier.control.simulator import physical_core_factor
from magcarrier.exceptions import StudyRunError
from magcarrier.lazy import lazy_exports
from magcarrier.rig.boards.calibration_trials import (
    CLOSED_LOOP_PATH,
    LOCKSTEP,
    calibrate_sim,
    closed_loop_path_length,
    closed_loop_run,
)
from magcarrier.rig.calibration.calibration_protocol import (
    CalibrationProtocol,
)
from magcarrier.rig.calibration.plant_calibration import PlantCalibration
from magcarrier.rig.calibration.plant_fit import COIL_LABELS, PlantFit
from magcarrier.validation import require, require_int, require_positive

__all__ = [
    "ALL_FOUR_2SE_COVERAGE",
    "ARMS",
    "CLOSED_LOOP_PATH",
    "COIL_TARGET_FRACTION",
    "LOCKSTEP",
    "QUICK_PROTOCOL",
    "REPRODUCE_RTOL",
    "TWO_SE_COVERAGE",
    "Params",
    "Result",
    "StudyRunError",
    "calibrate_sim",
    "closed_loop_path_length",
    "closed_loop_run",
    "degenerate_change",
    "draw_truth",
    "has_arm",
    "run",
    "run_trial",
    "summary",
    "tables",
    "worst_coil_pass_probability",
]

TWO_SE_COVERAGE = float(2 * stats.norm.cdf(2.0) - 1)
"""Coverage of an exact 2σ interval of a normal estimate, 2Φ(2) − 1 = 0.954."""

ALL_FOUR_2SE_COVERAGE = TWO_SE_COVERAGE**4
"""Probability that four independent exact 2σ intervals all hold their truth,
(2Φ(2) − 1)⁴ = 0.830 (the 2σ condition alone: also asking each factor to be within the
tolerance can only lower it)."""

COIL_TARGET_FRACTION = 0.9
"""The calibration's target: each coil's factor within the tolerance and inside its 2σ
interval in at least this fraction of the trials."""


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
        Closed-loop plant draws, 0 <= n_seeds <= n_trials (0: skip): run ``s`` is on
        trial ``s``'s plant with noise seed ``s``, in every arm of :data:`ARMS`.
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
        # closed-loop run s is on trial s's plant with trial s's fit: there must be a trial s
        within = f"<= n_trials = {self.n_trials} (closed-loop run s is on trial s's plant)"
        require(self.n_seeds <= self.n_trials, "n_seeds", self.n_seeds, within)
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
    positions, index ``s`` the run on plant draw ``s``; ``closed_loop_truth``: the true
    plant of each closed-loop run, (n_seeds,) list, entry ``s`` trial ``s``'s
    (:func:`draw_truth` ``(params, s)``); ``closed_loop_trial``: the trial whose plant and
    fitted calibration each run used, (n_seeds,) (``s``: the runs are on the trials'
    plants; the noise seed of run ``s`` is ``s`` too);
    ``source``: where the trials come from; ``record_check``: trial 0's re-run against a
    saved record (:func:`~magcarrier.experiments.rig_calibration_record.from_record`);
    ``record_path``: that record's file, as given.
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
    closed_loop_truth: list[PlantCalibration] = field(default_factory=list)
    closed_loop_trial: NDArray[np.int64] = field(
        default_factory=lambda: np.zeros(0, dtype=np.int64)
    )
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
        """``|rel_error| <= tolerance``, (n_trials, 4)."""
        return np.abs(self.rel_error) <= self.params.tolerance

    @property
    def within_2se(self) -> NDArray[np.bool_]:
        """``|fitted − true| <= 2 se``, (n_trials, 4)."""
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

    @property
    def reproduced(self) -> bool | None:
        """Whether trial 0's re-run reproduces the saved record (factors within
        :data:`REPRODUCE_RTOL`, latency equal); None without a record."""
        chk = self.record_check
        if chk is None:
            return None
        return bool(chk["latency_equal"] and chk["max_rel_diff"] <= REPRODUCE_RTOL)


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


def run_trial(params: Params, k: int) -> dict[str, Any]:
    """Trial ``k``: draw its plant, calibrate it in a temporary folder of its own.

    Returns
    -------
    dict
        ``true``, ``fitted``, ``se`` (4 core factors each), ``true_latency``,
        ``fitted_latency`` (frames), ``rig_time_s``, ``verdict``, the ``fit`` and the
        ``truth`` (the drawn plant; the closed-loop run on this draw uses both).
    """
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
        "truth": truth,
    }


ABORT_RETRIES = 1
"""How often a closed-loop run that ended ``"aborted"`` is run again (same plant, seed and
calibration). On the lockstep simulated rig an abort is a link, camera or detector error,
e.g. the simulated board answering too late on an overloaded machine, not an outcome of the
controller; lockstep makes the run's result independent of the load, so the retry gives
what an unloaded first attempt would. A run still aborted after the retries is scored as it
ended (its outcome says ``"aborted"``)."""


def _closed_loop(
    params: Params, truth: PlantCalibration, calibration: PlantCalibration | None, seed: int
) -> tuple[float, float, str]:
    """One closed-loop run on the plant ``truth``, in a temporary folder of its own (rerun
    after an abort: :data:`ABORT_RETRIES`)."""
    for _attempt in range(ABORT_RETRIES + 1):
        with tempfile.TemporaryDirectory() as root:
            out = closed_loop_run(
                truth, calibration, seed=seed, speed=params.speed, board=params.board, root=root
            )
        if out[2] != "aborted":
            break
    return out


ARMS = ("uncalibrated", "calibrated", "oracle")
"""The closed-loop arms, each on the same plant draws and noise seeds: the host with the
model's constants, with the trial's own fitted calibration (``rig run --calibration``), and
with the trial's true plant itself as its calibration (the oracle: the true coil factors
and latency; the host does not use the drift)."""


def _arm_calibration(trial: dict[str, Any], arm: str) -> PlantCalibration | None:
    """What the host of ``arm`` is given as its calibration on ``trial``'s plant."""
    return {"uncalibrated": None, "calibrated": trial["fit"].calibration,
            "oracle": trial["truth"]}[arm]  # fmt: skip


def _closed_loop_on_trial(
    params: Params, trial: dict[str, Any], arm: str, seed: int
) -> tuple[float, float, str]:
    """Closed-loop run of ``arm`` on ``trial``'s plant (a :func:`run_trial` dict), noise
    ``seed``. On dask ``trial`` is the trial's future: the run waits for that trial and
    reuses its fit, so no calibration is run again."""
    return _closed_loop(params, trial["truth"], _arm_calibration(trial, arm), seed)


def run(
    params: Params,
    *,
    scheduler: str | None = None,
    n_workers: int | None = None,
    on_task: Callable[[str, int, Any], None] | None = None,
) -> Result:
    """Calibrate ``n_trials`` unseen plants, then compare closed-loop runs on the first
    ``n_seeds`` of them (module docstring).

    Every trial and closed-loop run is a task of its own (its own seed, temporary
    folder and simulated board process); they run on dask.distributed
    (:func:`magcarrier.sweep.cluster.dask_client`) and the result is the same as a
    serial run's, whatever the workers or the order tasks finish in. A closed-loop run on
    draw ``s`` depends on trial ``s``'s task (its plant and fitted calibration).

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
        Called as each task finishes with ``("trial", k, dict)`` or ``(arm, s,
        (ise, sse, outcome))`` (progress, partial results of a long study).

    Returns
    -------
    Result
        With ``n_seeds``, every arm of :data:`ARMS` over the plant draws ``s =
        0..n_seeds-1`` (trial ``s``'s plant, noise seed ``s``).
    """
    from magcarrier.sweep.cluster import SERIAL, dask_client

    n_tasks = params.n_trials + len(ARMS) * params.n_seeds
    draws = range(params.n_seeds)
    note = on_task or (lambda kind, index, value: None)
    loops: dict[str, list[tuple[float, float, str]]] = {a: [] for a in ARMS}
    if scheduler == SERIAL or n_tasks == 1:
        trials = []
        for k in range(params.n_trials):
            trials.append(run_trial(params, k))
            note("trial", k, trials[-1])
        for s in draws:
            for arm in ARMS:
                loops[arm].append(_closed_loop_on_trial(params, trials[s], arm, s))
                note(arm, s, loops[arm][-1])
    else:
        from dask.distributed import as_completed

        with dask_client(scheduler, n_workers) as client:
            p = client.scatter(params, broadcast=True)
            # trials first (higher priority), then the closed-loop runs
            trial_f = [
                client.submit(run_trial, p, k, pure=False, priority=10)
                for k in range(params.n_trials)
            ]
            # a closed-loop task takes its trial's future: dask runs it after that trial, on
            # the trial's result (plant and fit), so no calibration is repeated
            futs = {
                arm: [
                    client.submit(_closed_loop_on_trial, p, trial_f[s], arm, s, pure=False)
                    for s in draws
                ]
                for arm in ARMS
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
        closed_loop_truth=[trials[s]["truth"] for s in draws],
        closed_loop_trial=np.arange(params.n_seeds, dtype=np.int64),
        outcomes={a: [r[2] for r in loops[a]] for a in loops},
    )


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
        ``z_abs_max``, ``source``, ``record_check`` if any, and with closed-loop draws
        ``ise_change_pct`` / ``sse_change_pct`` (mean over the plant draws of the per-draw
        relative change, %) with ``*_change_ci95_pct`` ([lo, hi], %, Student-t over the
        draws) and ``*_change_degenerate`` (:func:`degenerate_change`: the interval has zero
        width and is no evidence), the arms' means (mm²·s, µm) and ``closed_loop_draws``;
        with the oracle arm also, per metric, the oracle's change ``*_oracle_change_pct``
        (with ``*_oracle_change_ci95_pct``, ``*_oracle_change_degenerate``), its mean
        ``*_oracle_mean``, the calibrated arm against the oracle
        ``*_calibrated_vs_oracle_pct`` (with ``*_calibrated_vs_oracle_ci95_pct``,
        ``*_calibrated_vs_oracle_degenerate``) and ``*_share_of_oracle``
        (:func:`~magcarrier.analysis.statistics.share_of_oracle`, None unless the oracle's
        change is resolved by an interval of non-zero width, its change of the means has
        the same sign, and every run is finite) with ``*_share_of_oracle_ci95`` ([lo, hi],
        each None when not formed; both None when the bootstrap interval has zero width).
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
    if has_arm(r, "calibrated") and has_arm(r, "uncalibrated"):
        # every arm ran on the same plant draws with the same noise seeds: each change is
        # paired, draw by draw (paired_change), its interval over the plants
        for name, d in (("ise", r.ise_mm2s), ("sse", r.sse_um)):
            out |= _paired(f"{name}_change", d["uncalibrated"], d["calibrated"])
            out[f"{name}_uncalibrated_mean"] = float(d["uncalibrated"].mean())
            out[f"{name}_calibrated_mean"] = float(d["calibrated"].mean())
            if not has_arm(r, "oracle"):
                continue
            out |= _paired(f"{name}_oracle_change", d["uncalibrated"], d["oracle"])
            out[f"{name}_oracle_mean"] = float(d["oracle"].mean())
            # the calibrated arm against its target, the oracle: 0 when the calibration does
            # as well as knowing the plant (resolved only if the draws can tell them apart)
            out |= _paired(f"{name}_calibrated_vs_oracle", d["oracle"], d["calibrated"])
            # a share only of a change the oracle resolves (an interval of non-zero width),
            # and whose change of the means has the same sign as its mean per-draw change
            # (the two statistics can disagree)
            verdict = change_verdict(*out[f"{name}_oracle_change_ci95_pct"])
            if out[f"{name}_oracle_change_degenerate"]:
                verdict = UNRESOLVED
            gap = float(d["uncalibrated"].mean() - d["oracle"].mean())
            agree = (verdict == "lowers" and gap > 0) or (verdict == "raises" and gap < 0)
            finite = all(np.isfinite(d[a]).all() for a in ARMS)
            share = share_of_oracle(d) if agree and finite else (None, None, None)
            share = [v if v is not None and np.isfinite(v) else None for v in share]
            if share[1] is not None and share[1] == share[2]:  # a zero-width interval
                share[1:] = [None, None]
            out[f"{name}_share_of_oracle"] = share[0]
            out[f"{name}_share_of_oracle_ci95"] = share[1:]
        out["closed_loop_draws"] = int(r.ise_mm2s["calibrated"].size)
    return out


def degenerate_change(a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
    """Whether every pair gives the same relative change (b − a)/a, to round-off.

    Its Student-t interval then has zero width: it measures nothing about the spread over
    the draws, and no change is claimed from it
    (:func:`~magcarrier.analysis.statistics.zero_spread` of the per-pair changes).

    Parameters
    ----------
    a, b : ndarray, shape (n,)
        The two arms' values, paired by index.

    Returns
    -------
    bool
        False for fewer than two finite pairs (no interval at all, not a degenerate one).
    """
    return zero_spread(rel_change(np.asarray(a, dtype=float), np.asarray(b, dtype=float)))


def _paired(key: str, a: NDArray[np.float64], b: NDArray[np.float64]) -> dict[str, Any]:
    """``{key}_pct``, ``{key}_ci95_pct`` and ``{key}_degenerate`` of the paired change
    from ``a`` to ``b`` (:func:`~magcarrier.analysis.statistics.paired_change`, %)."""
    m, lo, hi = paired_change(a, b)
    return {
        f"{key}_pct": m,
        f"{key}_ci95_pct": [lo, hi],
        f"{key}_degenerate": degenerate_change(a, b),
    }


def has_arm(result: Result, arm: str) -> bool:
    """Whether ``result`` holds closed-loop draws of ``arm``."""
    d = result.ise_mm2s.get(arm)
    return d is not None and d.size > 0


def tables(result: Result) -> dict[str, dict[str, Any]]:
    """Per-trial and per-coil tables; with closed-loop draws also the per-draw table
    (``trial``: whose plant and fit the run used, ``noise_seed``, each arm's ISE and SSE)."""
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
    if has_arm(r, "calibrated") and has_arm(r, "uncalibrated"):
        n_draws = r.ise_mm2s["calibrated"].size
        trial = r.closed_loop_trial if r.closed_loop_trial.size else np.arange(n_draws)
        out["rig_calibration_closed_loop"] = {
            # draw s: trial s's plant and fit, noise seed s
            "trial": trial,
            "noise_seed": np.arange(n_draws),
            "ise_uncalibrated_mm2s": r.ise_mm2s["uncalibrated"],
            "ise_calibrated_mm2s": r.ise_mm2s["calibrated"],
            "sse_uncalibrated_um": r.sse_um["uncalibrated"],
            "sse_calibrated_um": r.sse_um["calibrated"],
        }
        if has_arm(r, "oracle"):
            out["rig_calibration_closed_loop"] |= {
                "ise_oracle_mm2s": r.ise_mm2s["oracle"],
                "sse_oracle_um": r.sse_um["oracle"],
            }
    return out


# The notebook's entry point, rig_calibration.obtain, is the record module's (it reads the
# saved record or runs the study); that module imports this one, so the name resolves on
# first access instead of by an import here.
__getattr__, __dir__ = lazy_exports(
    __name__, {"obtain": "magcarrier.experiments.rig_calibration_record"}
)
