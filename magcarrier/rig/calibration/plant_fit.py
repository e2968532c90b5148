"""Fit the rig's plant to a calibration dataset (:mod:`magcarrier.rig.calibration.calibration_protocol`).

The particle is overdamped (``m/c`` < 1 ms against a 33 ms frame), so between two
frames it moves at the velocity the force gives it. With the detections
``p_k`` (m) and the frame times ``t_k`` (s) the measured velocity
``(p_{k+1} − p_k)/(t_{k+1} − t_k)`` is modelled as ::

    v = (a/c)_model · ∇|Σ_j g_j I_j B_j|²(p̄_k) + v₀ + A p̄_k ,   I = I(row k − ℓ)

* ``g_j`` the field gain of coil ``j`` against the model (its effective core factor is
  ``g_j`` × the model's), ``B_j`` the model's unit field
  (:class:`magcarrier.physics.actuation.ActuationMap`, cross terms included), ``(a/c)``
  the model particle's mobility, ``p̄_k`` the midpoint of the two detections;
* ``I`` the currents the board applied: the recorded duties through the firmware's
  8-bit PWM (:func:`applied_duties`) and the coil calibration of the dataset;
* ``ℓ`` the camera latency in frames: frame ``k+1`` shows the motion under the
  command sent after frame ``k − ℓ``;
* ``v₀ + A p̄`` a slow affine drift (meniscus, flow);
* the particle's velocity relaxation ``τ = m/c`` (≈ 0.8 ms for the model particle): in
  a frame after a change of command it lags by ``τ/Δt`` of the change, which is
  modelled (ignoring it biases the gains low by about 0.2 % with 0.5 s pulses).

For each integer latency ``ℓ = 0 … max_latency`` :func:`scipy.optimize.least_squares`
fits ``g`` (4) and the drift (6); the latency is the profile's minimum (an integer:
exact, not rounded). Standard errors come from the Jacobian at the solution, as a
sandwich ``(JᵀJ)⁻¹ (Σ_{|l|≤L} Σ_k s_k s_{k+l}ᵀ) (JᵀJ)⁻¹`` over the per-frame scores
``s_k = J_kᵀ r_k`` (``L = FitOptions.hac_lags``): the velocity of differenced
detections has a lag-one correlation of −½, and the model's small errors persist
over a pulse, both of which the plain ``s²(JᵀJ)⁻¹`` would ignore.

A second pass drops outlier frame pairs (beyond ``outlier_sigma`` robust standard
deviations: a watchdog trip that switched the coils off for a frame, a glitch of the
detector) and refits. Bad datasets raise :class:`CalibrationDataError` naming what is missing: the
particle never moved, a coil never driven, a lost particle, too few frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from magcarrier.exceptions import CalibrationDataError
from magcarrier.rig.calibration.plant_calibration import PlantCalibration
from magcarrier.rig.link.coil_calibration import CoilCalibration
from magcarrier.validation import require, require_in_range, require_int, require_positive

__all__ = [
    "COIL_LABELS",
    "CalibrationDataError",
    "FitOptions",
    "PlantFit",
    "applied_duties",
    "fit_plant",
]

COIL_LABELS = ("+x", "-x", "+y", "-y")
_DUTY_COLUMNS = ("duty_px", "duty_mx", "duty_py", "duty_my")
_SCALE = 1e-6
"""Residuals in µm/s (conditioning)."""


@dataclass(frozen=True)
class FitOptions:
    """Settings of :func:`fit_plant`.

    Parameters
    ----------
    max_latency : int
        Largest latency tried, frames, 0-10.
    min_found : float
        Smallest fraction of frames with a detection, in (0, 1].
    min_travel : float
        Smallest extent of the particle's motion, m (below: "never moved").
    min_drive : float
        Smallest ``Σ I² Δt`` of each coil over the used frames, A²·s.
    min_frames : int
        Smallest number of usable frame pairs.
    hac_lags : int
        Lags of the sandwich standard errors, 0-30: the model's small errors are
        correlated over a pulse (15 frames), which the default 10 covers (measured on a
        70 s calibration run: with 2 lags the standard errors are 35 % smaller and one
        coil's error was 2.2σ; with 10, all within 1.4σ).
    outlier_sigma : float
        Frame pairs whose residual exceeds this many robust standard deviations are
        dropped before the second pass, > 2.
    """

    max_latency: int = 5
    min_found: float = 0.9
    min_travel: float = 20e-6
    min_drive: float = 1e-3
    min_frames: int = 100
    hac_lags: int = 10
    outlier_sigma: float = 8.0

    def __post_init__(self) -> None:
        require_int("max_latency", self.max_latency, minimum=0, maximum=10)
        require_in_range("min_found", self.min_found, 0.0, 1.0, lo_open=True)
        require_positive("min_travel", self.min_travel)
        require_positive("min_drive", self.min_drive)
        require_int("min_frames", self.min_frames, minimum=12)
        require_int("hac_lags", self.hac_lags, minimum=0, maximum=30)
        require(self.outlier_sigma > 2, "outlier_sigma", self.outlier_sigma, "> 2")


@dataclass
class PlantFit:
    """A fitted plant and how well the data determined it.

    Attributes
    ----------
    calibration : PlantCalibration
        The values with their standard errors (what the calibration file holds).
    latencies : ndarray, shape (L,)
        Latencies tried, frames.
    costs : ndarray, shape (L,)
        Sum of squared residuals at each latency, (µm/s)².
    t : ndarray, shape (n,)
        Time of each used frame pair, s.
    measured, predicted : ndarray, shape (n, 2)
        Measured and modelled velocity, m/s.
    drive : ndarray, shape (4,)
        ``Σ I² Δt`` of each coil over the used frames, A²·s.
    verdict : str
        ``"good"``, ``"fair"`` or ``"poor"``.
    problems : list of str
        Why the verdict is not ``"good"``.
    """

    calibration: PlantCalibration
    latencies: NDArray[np.int64]
    costs: NDArray[np.float64]
    t: NDArray[np.float64]
    measured: NDArray[np.float64]
    predicted: NDArray[np.float64]
    drive: NDArray[np.float64]
    verdict: str
    problems: list[str] = field(default_factory=list)

    @property
    def residuals(self) -> NDArray[np.float64]:
        """Measured − modelled velocity, (n, 2) m/s."""
        return self.measured - self.predicted

    @property
    def rms_residual(self) -> float:
        """RMS of the velocity residual per axis, m/s."""
        return float(np.sqrt(np.mean(self.residuals**2)))

    @property
    def latency_margin(self) -> float:
        """Cost of the second-best latency over the best's (> 1: how clearly it stands out)."""
        c = np.sort(self.costs)
        return float(c[1] / c[0]) if c.size > 1 and c[0] > 0 else float("inf")


def applied_duties(duties: ArrayLike) -> NDArray[np.float64]:
    """What the firmware applies for host duties (..., 4): wire units, duty cap, 8-bit PWM.

    ``round(d · 65535)`` capped at the spec's hard maximum, then
    ``(wire + 128) // 257 / 255`` (``rig/protocol/protocol.toml``).
    """
    from magcarrier.rig.link.protocol import SPEC

    full = int(SPEC.limits["duty_full_scale"])
    pwm = int(SPEC.limits["pwm_full_scale"])
    step = full // pwm
    d = np.clip(np.asarray(duties, dtype=float), 0.0, 1.0)
    wire = np.minimum(np.rint(d * full), SPEC.hard_max_duty)
    return ((wire + step // 2) // step) / pwm


def _coils_of(meta: dict[str, Any]) -> CoilCalibration:
    c = dict(meta.get("coils") or {})
    c.pop("gains", None)
    c.pop("currents_are", None)
    if isinstance(c.get("coil_resistance"), list):
        c["coil_resistance"] = tuple(c["coil_resistance"])
    return CoilCalibration(**c) if c else CoilCalibration.from_spec()


def _model_core_factor(meta: dict[str, Any], given: float | None) -> float:
    if given is not None:
        return require_positive("model_core_factor", given)
    model = meta.get("model") or {}
    if "core_factor" in model:
        return float(model["core_factor"])
    from magcarrier.control.simulator import physical_core_factor

    return physical_core_factor()


def _check(ds: Any, opts: FitOptions) -> None:
    missing = [
        c
        for c in ("t_s", "frame_index", "found", "det_x_m", "det_y_m", *_DUTY_COLUMNS)
        if c not in ds.columns
    ]
    if missing:
        raise CalibrationDataError(f"dataset {ds.path}: no column(s) {', '.join(missing)}")
    n = ds.n_rows
    if n < opts.min_frames:
        raise CalibrationDataError(
            f"dataset {ds.path}: {n} frames, at least {opts.min_frames} are needed"
        )
    found = ds["found"] > 0.5
    if ds.outcome == "lost" or found.mean() < opts.min_found:
        first_miss = ds["t_s"][np.argmax(~found)] if (~found).any() else float("nan")
        raise CalibrationDataError(
            f"particle lost: detected in {int(found.sum())} of {n} frames "
            f"(need {opts.min_found:.0%}; first miss at t = {first_miss:.2f} s, "
            f"run outcome {ds.outcome!r})"
        )
    xy = np.column_stack([ds["det_x_m"], ds["det_y_m"]])[found]
    extent = np.ptp(xy, axis=0)
    if np.all(extent < opts.min_travel):
        raise CalibrationDataError(
            "the particle never moved: its detections span "
            f"{extent[0] * 1e6:.1f} x {extent[1] * 1e6:.1f} µm (need {opts.min_travel * 1e6:.0f} µm); "
            "are the coils powered and the particle free?"
        )


def _pairs(ds: Any, lag: int) -> NDArray[np.intp]:
    """Rows ``k`` whose frame ``k+1`` follows directly, with the rows of the commands
    sent ``lag`` and ``lag + 1`` frames before; shape (n, 3)."""
    fi = np.rint(ds["frame_index"]).astype(np.int64)
    found = ds["found"] > 0.5
    row_of = {int(f): i for i, f in enumerate(fi)}
    k = np.arange(len(fi) - 1)
    ok = (fi[1:] - fi[:-1] == 1) & found[:-1] & found[1:]
    lagged = np.array([row_of.get(int(f) - lag, -1) for f in fi[:-1]])
    before = np.array([row_of.get(int(f) - lag - 1, -1) for f in fi[:-1]])
    ok &= (lagged >= 0) & (before >= 0)
    return np.column_stack([k[ok], lagged[ok], before[ok]])


def _sandwich(jac: NDArray[np.float64], r: NDArray[np.float64], lags: int) -> NDArray[np.float64]:
    """Covariance of the parameters from the Jacobian (2n, p) and residuals (2n,)."""
    p = jac.shape[1]
    jf = jac.reshape(-1, 2, p)
    s = np.einsum("kap,ka->kp", jf, r.reshape(-1, 2))  # per-frame scores (n, p)
    meat = s.T @ s
    for lag in range(1, lags + 1):
        c = s[lag:].T @ s[:-lag]
        meat += c + c.T
    w, v = np.linalg.eigh(meat)
    meat = (v * np.maximum(w, 0.0)) @ v.T  # keep it positive semi-definite
    bread = np.linalg.pinv(jac.T @ jac)
    return bread @ meat @ bread


def fit_plant(
    dataset: Any,
    *,
    model_core_factor: float | None = None,
    options: FitOptions | None = None,
    actuation: Any = None,
) -> PlantFit:
    """Fit per-coil gains, latency and drift to a calibration dataset (module docstring).

    Parameters
    ----------
    dataset : RigDataset or path
        A calibration run (:func:`magcarrier.rig.run.dataset.load`).
    model_core_factor : float, optional
        The model's core factor (default the dataset's ``meta.model.core_factor``, else
        :func:`magcarrier.control.simulator.physical_core_factor`).
    options : FitOptions, optional
        Limits and settings.
    actuation : ActuationMap, optional
        The model's unit-field map (default ``default_actuation(core_factor=...)``).

    Returns
    -------
    PlantFit

    Raises
    ------
    CalibrationDataError
        When the dataset cannot determine the plant (message says what is missing).
    """
    from magcarrier.control.simulator import default_actuation
    from magcarrier.physics.particle import Particle
    from magcarrier.rig.run.dataset import load

    ds = load(dataset) if isinstance(dataset, str | Path) else dataset
    opts = options if options is not None else FitOptions()
    _check(ds, opts)
    meta = ds.meta
    cf = _model_core_factor(meta, model_core_factor)
    act = actuation if actuation is not None else default_actuation(core_factor=cf)
    particle = Particle()
    # overdamped: v = F / c = (a / c) ∇|B|², so a / c maps the field model to velocities
    mobility = particle.magnetic_coefficient / particle.drag_coefficient
    tau = particle.mass / particle.drag_coefficient  # s, velocity relaxation
    coils = _coils_of(meta)
    duties = np.column_stack([ds[c] for c in _DUTY_COLUMNS])
    # the currents the board applied (8-bit PWM), not those asked for: the quantisation
    # would otherwise bias the gains; a row without a duty (NaN) counts as coils off
    currents = coils.currents(applied_duties(np.nan_to_num(duties)))
    t = ds["t_s"]
    xy = np.column_stack([ds["det_x_m"], ds["det_y_m"]])

    def design(lag: int) -> tuple[Any, ...]:
        # the velocity over frames k → k+1 is driven by the command of row kl (sent after
        # frame k − lag) and relaxes from that of row kb, the one before; the field is taken
        # at the interval's midpoint, where the difference quotient is the velocity to second
        # order
        pr = _pairs(ds, lag)
        k, kl, kb = pr[:, 0], pr[:, 1], pr[:, 2]
        dt = t[k + 1] - t[k]
        v = (xy[k + 1] - xy[k]) / dt[:, None]
        mid = 0.5 * (xy[k + 1] + xy[k])
        return k, v, mid, (currents[kl], currents[kb], tau / dt), dt

    def model(theta: NDArray[np.float64], mid: Any, cur: Any) -> NDArray[np.float64]:
        # the particle reaches the new velocity with the time constant τ = m/c: over a
        # frame it lags by τ/Δt of the velocity change since the previous command
        # the field is linear in each coil's current, so a coil's gain scales its current
        # (the force goes as g²); the drift is fitted in the residuals' unit (µm/s, and
        # µm/s per m for its gradient)
        g, v0, a = theta[:4], theta[4:6] * _SCALE, theta[6:10].reshape(2, 2) * _SCALE
        now, before, lag_frac = cur
        v_now = act.grad_b2(mid, now * g)
        v_before = act.grad_b2(mid, before * g)
        magnetic = mobility * (v_now - lag_frac[:, None] * (v_now - v_before))
        return magnetic + v0 + mid @ a.T

    theta0 = np.concatenate([np.ones(4), np.zeros(6)])  # the model's core factor, no drift
    # the latency is a whole number of frames: profile the cost over the integers instead
    # of fitting it as a continuous parameter
    lags = np.arange(opts.max_latency + 1)
    costs = np.full(lags.size, np.inf)
    fits: dict[int, Any] = {}
    for lag in lags:
        k, v, mid, cur, dt = design(int(lag))
        if k.size < opts.min_frames:
            continue
        # a coil that carried (almost) no current leaves its gain undetermined
        drive = (cur[0] ** 2 * dt[:, None]).sum(axis=0)
        weak = [COIL_LABELS[j] for j in range(4) if drive[j] < opts.min_drive]
        if weak:
            raise CalibrationDataError(
                f"coil(s) {', '.join(weak)} never pulsed: Σ I²·Δt = "
                + ", ".join(f"{drive[j]:.2g}" for j in range(4))
                + f" A²·s for (+x, -x, +y, -y), need {opts.min_drive:g} each"
            )

        def resid(theta: NDArray[np.float64], v: Any = v, mid: Any = mid, cur: Any = cur) -> Any:
            return ((v - model(theta, mid, cur)) / _SCALE).ravel()

        sol = least_squares(resid, theta0, method="trf", x_scale="jac")
        # second pass without outlier frames (a watchdog trip, a detector glitch): beyond
        # opts.outlier_sigma robust standard deviations (MAD) on either axis: 1.4826·MAD is
        # σ for Gaussian residuals, and the outliers themselves barely move it
        r = sol.fun.reshape(-1, 2)
        sigma = 1.4826 * np.median(np.abs(r - np.median(r, axis=0)), axis=0)
        keep = np.all(np.abs(r) <= opts.outlier_sigma * np.maximum(sigma, 1e-12), axis=1)
        if not keep.all():
            k, v, mid, dt = k[keep], v[keep], mid[keep], dt[keep]
            cur = tuple(c[keep] for c in cur)

            def resid(
                theta: NDArray[np.float64], v: Any = v, mid: Any = mid, cur: Any = cur
            ) -> Any:
                return ((v - model(theta, mid, cur)) / _SCALE).ravel()

            sol = least_squares(resid, sol.x, method="trf", x_scale="jac")  # from pass one
        costs[lag] = 2.0 * sol.cost  # least_squares' cost is ½ Σ r²
        fits[int(lag)] = (sol, k, v, mid, cur, dt, drive, int((~keep).sum()))
    if not fits:
        raise CalibrationDataError(
            f"fewer than {opts.min_frames} consecutive frame pairs with detections"
        )
    best = int(lags[np.argmin(costs)])
    sol, k, v, mid, cur, dt, drive, rejected = fits[best]
    # sandwich, not s²(JᵀJ)⁻¹: differenced detections are correlated from frame to frame
    # (module docstring); the errors are those at the chosen latency (its margin is checked)
    cov = _sandwich(sol.jac, sol.fun, opts.hac_lags)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    theta = sol.x
    g = np.abs(theta[:4])  # the force depends on g² only: report the positive root

    radius = radius_se = None
    cal_meta = meta.get("calibration") or {}
    if "det_radius_px" in ds.columns and "pixel_size" in cal_meta:
        r_px = ds["det_radius_px"][np.isfinite(ds["det_radius_px"])]
        if r_px.size:
            radius = float(np.median(r_px) * cal_meta["pixel_size"])
            # standard error of a median: √(π/2) ≈ 1.2533 times that of a mean (Gaussian)
            radius_se = float(1.2533 * np.std(r_px) / np.sqrt(r_px.size) * cal_meta["pixel_size"])

    rel = se[:4] / g
    problems: list[str] = []
    if np.any(rel > 0.1):
        bad = [COIL_LABELS[j] for j in range(4) if rel[j] > 0.1]
        problems.append(f"coil factor(s) {', '.join(bad)} not identifiable (standard error > 10 %)")
    elif np.any(rel > 0.02):
        problems.append(f"coil factor standard errors up to {rel.max():.1%}")
    c_sorted = np.sort(costs[np.isfinite(costs)])
    margin = c_sorted[1] / c_sorted[0] if c_sorted.size > 1 and c_sorted[0] > 0 else np.inf
    if margin < 1.05:
        problems.append(f"latency not clearly determined (next-best cost only {margin:.3f}x)")
    # poor when a coil factor or the latency is not determined, fair for loose errors only
    verdict = "good" if not problems else ("poor" if "not" in " ".join(problems) else "fair")

    calibration = PlantCalibration(
        core_factors=tuple(cf * g),  # the field is linear in the core factor
        model_core_factor=cf,
        latency_frames=best,
        drift_velocity=tuple(theta[4:6] * _SCALE),
        drift_gradient=tuple(theta[6:10] * _SCALE),
        core_factors_se=tuple(cf * se[:4]),
        drift_velocity_se=tuple(se[4:6] * _SCALE),
        drift_gradient_se=tuple(se[6:10] * _SCALE),
        particle_radius=radius,
        particle_radius_se=radius_se,
        source={
            "dataset": str(ds.path),
            "dataset_kind": meta.get("kind"),
            "protocol": meta.get("protocol"),
            "fit": {
                "method": "scipy.optimize.least_squares (trf), latency profiled over integers",
                "latencies_tried": lags.tolist(),
                "costs_um2_s2": [float(c) for c in costs],
                "frame_pairs": int(k.size),
                "outlier_pairs_dropped": rejected,
                "rms_residual_m_s": float(np.sqrt(np.mean((sol.fun * _SCALE) ** 2))),
                "standard_errors": f"Jacobian sandwich, {opts.hac_lags} lags",
                "drive_A2s": drive.tolist(),
            },
            "verdict": verdict,
            "problems": problems,
        },
    )
    require(np.all(np.isfinite(g)), "fit", g, "finite coil gains")
    predicted = model(theta, mid, cur)
    return PlantFit(
        calibration=calibration,
        latencies=lags,
        costs=costs,
        t=t[k],
        measured=v,
        predicted=predicted,
        drive=drive,
        verdict=verdict,
        problems=problems,
    )
