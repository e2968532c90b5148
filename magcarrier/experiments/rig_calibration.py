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
positions (mean and 95 % interval of the paired differences).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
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
    "LOCKSTEP",
    "Params",
    "Result",
    "calibrate_sim",
    "closed_loop_run",
    "draw_truth",
    "figures",
    "run",
    "section",
    "tables",
]

LOCKSTEP = {"realtime": False, "watchdog_timeout_s": 2.0, "link_timeout_s": 0.5}
"""Simulated-rig options of the study: lockstep, with the firmware's watchdog and the link's
timeout long enough that a loaded machine's stalls do not trip them (results independent
of machine load; :class:`~magcarrier.rig.simulated_rig.SimRigOptions`)."""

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
        Closed-loop seeds per arm (uncalibrated, calibrated), >= 0 (0: skip).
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
    def for_mode(cls, quick: bool, n_trials: int = 2, n_seeds: int = 0) -> Params:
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
    ``ise_mm2s`` and ``sse_um``: ``{"uncalibrated": (n_seeds,), "calibrated": (n_seeds,)}``
    from the true positions; ``closed_loop_truth``: the plant of the closed-loop runs.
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

    path = np.array([[-0.8e-3, -0.4e-3], [0.8e-3, 0.4e-3]])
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


CLOSED_LOOP_TRUTH = PlantCalibration(
    core_factors=tuple(physical_core_factor() * np.array([0.78, 0.92, 0.8, 1.0])),
    model_core_factor=physical_core_factor(),
    latency_frames=2,
    drift_velocity=(4e-6, -3e-6),
    source={"role": "mismatched plant of the closed-loop comparison"},
)
"""The closed-loop comparison's plant: coils 8-22 % weaker than the model, two frames
of latency (the host assumes one), a few µm/s of drift."""


def run(params: Params) -> Result:
    """Calibrate ``n_trials`` unseen plants, then compare closed-loop runs (module docstring)."""
    true, fitted, se, tl, fl, rt, verdicts = [], [], [], [], [], [], []
    example = None
    with tempfile.TemporaryDirectory() as root:
        for k in range(params.n_trials):
            truth = draw_truth(params, k)
            fit, rig_time = calibrate_sim(
                truth, params.protocol, seed=params.seed + k, board=params.board, root=root
            )
            c = fit.calibration
            true.append(truth.core_factors)
            fitted.append(c.core_factors)
            se.append(c.core_factors_se)
            tl.append(truth.latency_frames)
            fl.append(c.latency_frames)
            rt.append(rig_time)
            verdicts.append(fit.verdict)
            example = example or fit
        ise_d: dict[str, list[float]] = {"uncalibrated": [], "calibrated": []}
        sse_d: dict[str, list[float]] = {"uncalibrated": [], "calibrated": []}
        outcomes: dict[str, list[str]] = {"uncalibrated": [], "calibrated": []}
        cal = None
        if params.n_seeds:
            cal_fit, _ = calibrate_sim(
                CLOSED_LOOP_TRUTH, params.protocol, seed=10_000, board=params.board, root=root
            )
            cal = cal_fit.calibration
            for s in range(params.n_seeds):
                for arm, c in (("uncalibrated", None), ("calibrated", cal)):
                    e, sse, outcome = closed_loop_run(
                        CLOSED_LOOP_TRUTH, c, seed=s, speed=params.speed, board=params.board,
                        root=root,
                    )  # fmt: skip
                    ise_d[arm].append(e)
                    sse_d[arm].append(sse)
                    outcomes[arm].append(outcome)
    assert example is not None
    return Result(
        params=params,
        true=np.array(true),
        fitted=np.array(fitted),
        se=np.array(se),
        true_latency=np.array(tl),
        fitted_latency=np.array(fl),
        rig_time_s=np.array(rt),
        verdicts=verdicts,
        example=example,
        ise_mm2s={k: np.array(v) for k, v in ise_d.items()},
        sse_um={k: np.array(v) for k, v in sse_d.items()},
        closed_loop_truth=CLOSED_LOOP_TRUTH if params.n_seeds else None,
        outcomes=outcomes,
    )


def _paired(a: NDArray[np.float64], b: NDArray[np.float64]) -> tuple[float, float, float]:
    """Mean relative change (b − a)/a in % with a 95 % t-interval over the pairs."""
    d = (b - a) / a * 100
    if d.size < 2:
        return float(d.mean()) if d.size else float("nan"), float("nan"), float("nan")
    half = stats.t.ppf(0.975, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size)
    return float(d.mean()), float(d.mean() - half), float(d.mean() + half)


def summary(result: Result) -> dict[str, Any]:
    """The headline numbers (also what the benchmark reports)."""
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
    }
    if r.ise_mm2s.get("calibrated") is not None and r.ise_mm2s["calibrated"].size:
        for name, d in (("ise", r.ise_mm2s), ("sse", r.sse_um)):
            m, lo, hi = _paired(d["uncalibrated"], d["calibrated"])
            out[f"{name}_change_pct"] = m
            out[f"{name}_change_ci95_pct"] = [lo, hi]
            out[f"{name}_uncalibrated_mean"] = float(d["uncalibrated"].mean())
            out[f"{name}_calibrated_mean"] = float(d["calibrated"].mean())
        out["closed_loop_seeds"] = int(r.ise_mm2s["calibrated"].size)
    return out


def section(result: Result) -> tuple[list[Row], str]:
    """Report rows and notes (every number from ``result``)."""
    s = summary(result)
    p = result.params
    rows = [
        Row("issue 14", "trials with the coil's factor within 5 % and inside 2σ (worst coil)",
            "≥ 90 %", f"{s['coil_ok_fraction_min']:.0%}", "", f"{s['trials']} unseen plants"),
        Row("issue 14", "trials with all four coils within 5 % and inside 2σ", None,
            f"{s['trials_ok_fraction']:.0%}", "", "≈ 83 % expected for exact 2σ intervals"),
        Row("issue 14", "largest |fitted − true| / true", None,
            f"{s['max_abs_rel_error'] * 100:.2f}", "%", ""),
        Row("issue 14", "coil factors inside their 2σ interval", "≈ 95 %",
            f"{s['within_2se_fraction']:.0%}", "", "all coils of all trials"),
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
    if "ise_change_pct" in s:
        for name, label in (("ise", "ISE"), ("sse", "SSE")):
            lo, hi = s[f"{name}_change_ci95_pct"]
            rows.append(
                Row("issue 14", f"closed loop {label}, calibrated vs not", None,
                    f"{s[f'{name}_change_pct']:+.1f}", "%",
                    f"95 % CI [{lo:+.1f}, {hi:+.1f}] %, {s['closed_loop_seeds']} seeds")
            )  # fmt: skip
        notes.append(
            f"Closed loop on a mismatched plant ({s['closed_loop_seeds']} seeds per arm, A-NPID, "
            f"straight 1.8 mm reference at {p.speed * 1e6:.0f} µm/s): ISE "
            f"{s['ise_uncalibrated_mean']:.3g} → {s['ise_calibrated_mean']:.3g} mm²·s "
            f"({s['ise_change_pct']:+.1f} %, 95 % CI {s['ise_change_ci95_pct'][0]:+.1f} to "
            f"{s['ise_change_ci95_pct'][1]:+.1f} %), SSE {s['sse_uncalibrated_mean']:.3g} → "
            f"{s['sse_calibrated_mean']:.3g} µm ({s['sse_change_pct']:+.1f} %, 95 % CI "
            f"{s['sse_change_ci95_pct'][0]:+.1f} to {s['sse_change_ci95_pct'][1]:+.1f} %)."
        )
    else:
        notes.append("Closed-loop comparison not run in this mode (n_seeds = 0).")
    return rows, "\n\n".join(notes)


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
    out = {"rig_calibration_trials": cols}
    if r.ise_mm2s.get("calibrated") is not None and r.ise_mm2s["calibrated"].size:
        out["rig_calibration_closed_loop"] = {
            "seed": np.arange(r.ise_mm2s["calibrated"].size),
            "ise_uncalibrated_mm2s": r.ise_mm2s["uncalibrated"],
            "ise_calibrated_mm2s": r.ise_mm2s["calibrated"],
            "sse_uncalibrated_um": r.sse_um["uncalibrated"],
            "sse_calibrated_um": r.sse_um["calibrated"],
        }
    return out


def figures(result: Result) -> dict[str, Figure]:
    """Fitted vs true factors over the trials, and one trial's residuals."""
    from magcarrier.plotting.rig_calibration import plot_rig_calibration

    r = result
    return {
        "rig_calibration": plot_rig_calibration(
            r.true, r.fitted, r.se, r.example, r.params.tolerance
        )
    }
