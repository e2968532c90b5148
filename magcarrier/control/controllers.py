"""Discrete-time per-axis controllers: PID, NPID (Eq 23–24) and A-NPID (Eq 25–34).

All three share one interface. A controller is a frozen parameter dataclass whose
fields may be scalars or arrays broadcastable to a *batch shape* (one gain set per
run, e.g. for tuning). It owns no mutable state: ``init_state(batch_shape)``
returns an explicit state (a ``NamedTuple`` of arrays, gains included so they can
be logged) and ``step(state, reference, measurement, dt) -> (state, output)``
advances it by one sample. ``reference``/``measurement`` have shape
``batch_shape`` and the unit of the controlled quantity (m for position);
``output`` has the unit the gains map to (A in the paper's reading, N when the
command is a force).

Choices the paper leaves open (documented and tested in ``tests/test_controllers.py``):

* **Integral** acts on the tracking error ``e = r - y``; the state is ``z = ∫e dt``
  (rectangle rule, ``z += e·dt`` after the output) and the control law multiplies
  it by the *current* gain, ``(k_i + τ_n2(e))·z``, exactly as Eq 23 is written.
  Anti-windup is conditional integration (clamping): ``z`` is frozen while the
  output is saturated and the error would drive it further into saturation.
* **Derivative** acts on the measurement by default (``derivative_on="measurement"``,
  ``D = -(k_d+τ_n3)·dy_f/dt``: no kick when the reference jumps), or on the error
  (``"error"``, as Eq 23 is written, which adds the reference's velocity). The signal
  is first passed through a first-order low-pass ``1/(T_f s + 1)`` discretised
  exactly for a held input, ``s_f ← s_f + (1 - e^{-dt/T_f})(s - s_f)``, and
  differentiated by a backward difference; ``T_f = 0`` is the raw backward difference.
* **Non-linear terms** (Eq 24) are ``τ_ni = v_i·cosh(w_i·e)`` added to the gains; ``w_i``
  has the inverse unit of the error (1/m). Eq 24 literally is ``v_i = 1``, which makes
  ``τ_ni ≥ 1`` *in whatever units the gains have*: with ``w_i = 0`` an NPID equals a PID
  whose gains are one unit larger. In SI (A per m of error) a derivative gain of
  1 A·s/m already destabilises the paper's plant at 30 fps, so the scale ``v_i`` (unit of
  the matching gain) is a parameter: ``v_i = 1`` reproduces Eq 24, smaller values keep
  the idea (a gain growing with ``|e|`` as ``v_i·w_i²e²/2``) at our units. The terms only
  matter where ``w_i·|e|`` is of order 1: with the gain files' ``w ≈ 10³/m`` and
  :func:`magcarrier.control.gains.controller_from_gains`'s default ``v = 0.01`` they add
  ≈ 0.5 % to the gains at 100 µm. :mod:`magcarrier.experiments.ablation` sets them from
  the errors that occur (``w_i = x/e95``, ``v_i = s·k_i/cosh(x)``: the share ``s`` of the
  gain at the 95th-percentile error) and reports what they do.
* **Adaptation** (A-NPID, MIT rule Eq 26): the reference model ``y_m = K_m/(T_m s+1) r``
  and the sensitivity filter ``σ_p = K²/(T_m s+1) e`` (Eq 31) are first-order lags
  discretised exactly for a held input (:func:`first_order_lag_step`);
  ``σ_i = (1/s) σ_p`` is integrated exactly over the step (Eq 33) and
  ``σ_d = s σ_p = (K² e - σ_p)/T_m`` is the filter's exact derivative (Eq 34), so no
  numerical differentiation is needed. The gains follow forward Euler,
  ``k ← k - γ·dt·e_m·σ`` (:func:`mit_rule_step`), with ``e_m = y - y_m`` (Eq 30), and are
  projected on ``[gain_min, gain_max]``. At each sample the output uses the gains
  *before* that sample's update. The model and filters start at the first
  measurement (no initial model error).
* **Normalised MIT rule** (``adaptation="normalized"``; not in the paper). The plain
  rule's adaptation speed grows with the square of the signal level (Åström &
  Wittenmark 1995, §5.3): with a large, slowly varying ``σ_i`` (e.g. the integral that
  holds the particle against the wall meniscus) a fixed ``γ_2`` becomes unstable. The
  normalised rule (A&W §5.4) divides by the sensitivity's power,
  ``k ← k - γ·dt·e_m·σ/(α_σ + σ²)``, which makes the update invariant to the signal
  amplitude once ``σ² ≫ α_σ``. Each gain is normalised by its *own* sensitivity
  (``σ_p, σ_i, σ_d`` have the units m, m·s and m/s, so the vector form ``φᵀφ`` would add
  unlike units); the single regulariser ``alpha`` (unit of ``σ_p²``) is carried to the
  others with ``T_m``: ``α_p = α``, ``α_i = α·T_m²``, ``α_d = α/T_m²``. ``γ_i`` then
  has the unit of its gain per second (for ``|σ| ≫ sqrt(α_σ)`` a gain moves at most
  ``γ_i·|e_m/σ|`` per second).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import (
    require,
    require_positive,
    require_positive_array,
)

__all__ = [
    "ANPID",
    "NPID",
    "PID",
    "ANPIDState",
    "Controller",
    "PIDState",
    "first_order_lag_step",
    "mit_rule_step",
]

Array = NDArray[np.float64]


def _bshape(batch_shape: int | tuple[int, ...]) -> tuple[int, ...]:
    return (batch_shape,) if isinstance(batch_shape, int | np.integer) else tuple(batch_shape)


def first_order_lag_step(
    x: ArrayLike, u: ArrayLike, dt: float, time_constant: ArrayLike, gain: ArrayLike = 1.0
) -> Array:
    """Advance ``x' = (gain·u - x)/T`` by ``dt`` exactly for an input held over the step.

    Parameters
    ----------
    x : array_like, shape (...)
        Filter output at the start of the step.
    u : array_like, shape (...)
        Input, held constant over the step (zero-order hold).
    dt : float
        Step, s.
    time_constant : array_like
        ``T`` (s, > 0), broadcastable to ``x``.
    gain : array_like
        DC gain ``K`` of ``K/(T s + 1)``.

    Returns
    -------
    ndarray, shape (...)
        Output at the end of the step.
    """
    a = np.exp(-dt / np.asarray(time_constant, dtype=float))
    target = np.asarray(gain, dtype=float) * np.asarray(u, dtype=float)
    return target + (np.asarray(x, dtype=float) - target) * a


def mit_rule_step(
    theta: ArrayLike,
    gamma: ArrayLike,
    model_error: ArrayLike,
    sensitivity: ArrayLike,
    dt: float,
    alpha: ArrayLike | None = None,
) -> Array:
    """One forward-Euler step of the MIT rule ``dθ/dt = -γ·e_m·∂e_m/∂θ`` (Eq 26).

    With ``alpha`` given, the normalised MIT rule of Åström & Wittenmark (§5.4),
    ``dθ/dt = -γ·e_m·σ/(α + σ²)`` with ``σ = ∂e_m/∂θ``.

    Parameters
    ----------
    theta : array_like, shape (...)
        Parameter before the step.
    gamma : array_like
        Adaptation rate γ (unit: that of θ per (e_m·σ·s)).
    model_error : array_like, shape (...)
        ``e_m = y - y_m``.
    sensitivity : array_like, shape (...)
        ``∂e_m/∂θ`` (a filtered signal, Eq 31–34).
    dt : float
        Step, s.
    alpha : array_like, optional
        Regulariser of the normalisation (> 0, unit of ``σ²``); None: the plain rule.

    Returns
    -------
    ndarray, shape (...)
        Parameter after the step.

    Raises
    ------
    ParameterError
        If ``alpha`` is not finite and > 0.
    """
    if alpha is not None:
        alpha = require_positive_array("alpha", alpha, unit="unit of the sensitivity squared")
    return _mit(theta, gamma, model_error, sensitivity, dt, alpha)


def _mit(
    theta: ArrayLike,
    gamma: ArrayLike,
    model_error: ArrayLike,
    sensitivity: ArrayLike,
    dt: float,
    alpha: ArrayLike | None,
) -> Array:
    """:func:`mit_rule_step` without validation (inner loop)."""
    sig = np.asarray(sensitivity, dtype=float)
    grad = np.asarray(model_error, dtype=float) * sig
    if alpha is not None:
        grad = grad / (alpha + sig * sig)
    return np.asarray(theta, dtype=float) - np.asarray(gamma, dtype=float) * dt * grad


class PIDState(NamedTuple):
    """State of :class:`PID` and :class:`NPID`, every field of shape ``batch_shape``.

    ``integral`` is ``∫e dt`` (error unit·s); ``filtered`` the low-passed derivative
    signal; ``started`` is False until the first sample; ``kp, ki, kd`` the linear gains
    and ``kp_eff, ki_eff, kd_eff`` the gains actually applied at the last sample
    (linear + τ_ni); ``output`` the last (saturated) output.
    """

    integral: Array
    filtered: Array
    started: NDArray[np.bool_]
    kp: Array
    ki: Array
    kd: Array
    kp_eff: Array
    ki_eff: Array
    kd_eff: Array
    output: Array


_ADAPTATION_FIELDS = ("model", "sens_p", "sens_i", "model_error")

ANPIDState = NamedTuple(  # type: ignore[misc]  # PIDState's fields + the adaptation states
    "ANPIDState",
    [*PIDState.__annotations__.items(), *((name, Array) for name in _ADAPTATION_FIELDS)],
)
ANPIDState.__doc__ = """State of :class:`ANPID`: the :class:`PIDState` fields plus the adaptation states.

``model`` is ``y_m`` (reference-model output), ``sens_p`` the filter state
``σ_p``, ``sens_i`` its integral ``σ_i``, ``model_error`` the last ``e_m``.
"""


@dataclass(frozen=True, eq=False)
class PID:
    """PID with output limits, clamping anti-windup and a filtered derivative.

    Parameters
    ----------
    kp, ki, kd : float or array_like
        Gains (>= 0), in output unit per error unit (·1/s for ``ki``, ·s for ``kd``);
        arrays broadcast to the batch shape (one gain set per run).
    tf : float
        Time constant of the derivative's first-order filter, s (>= 0; 0 = none).
    u_min, u_max : float
        Output limits (``u_min < u_max``; ±inf for none).
    derivative_on : {"measurement", "error"}
        Signal the derivative acts on (see the module docstring).

    Examples
    --------
    >>> from magcarrier import PID
    >>> pid = PID(kp=[1.0, 2.0], ki=0.5)  # a batch of two gain sets
    >>> state = pid.init_state(2)
    >>> state, u = pid.step(state, reference=[1.0, 1.0], measurement=[0.0, 0.0], dt=0.1)
    >>> u.tolist()
    [1.0, 2.0]
    """

    kp: ArrayLike = 1.0
    ki: ArrayLike = 0.0
    kd: ArrayLike = 0.0
    tf: float = 0.0
    u_min: float = -np.inf
    u_max: float = np.inf
    derivative_on: Literal["measurement", "error"] = "measurement"

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            require_positive_array(name, getattr(self, name), allow_zero=True)
        tf = float(self.tf)
        require(np.isfinite(tf) and tf >= 0, "tf", self.tf, ">= 0 (s)")
        require(not np.isnan(self.u_min), "u_min", self.u_min, "a number")
        require(
            not np.isnan(self.u_max) and self.u_max > self.u_min,
            "u_max",
            self.u_max,
            f"> u_min ({self.u_min})",
        )
        require(
            self.derivative_on in ("measurement", "error"),
            "derivative_on",
            self.derivative_on,
            "'measurement' or 'error'",
        )

    # -- non-linear part (zero for the plain PID) -------------------------------------------
    def _tau(self, e: Array) -> tuple[Array | float, Array | float, Array | float]:
        return 0.0, 0.0, 0.0

    def init_state(self, batch_shape: int | tuple[int, ...] = ()) -> PIDState:
        """Return the initial state for ``batch_shape`` runs (zero integral, not started)."""
        shape = _bshape(batch_shape)
        z = np.zeros(shape)
        kp, ki, kd = (np.broadcast_to(np.asarray(g, float), shape).copy() for g in self._gains())
        return PIDState(
            z,
            z.copy(),
            np.zeros(shape, bool),
            kp,
            ki,
            kd,
            kp.copy(),
            ki.copy(),
            kd.copy(),
            z.copy(),
        )

    def _gains(self) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
        return self.kp, self.ki, self.kd

    def _law(
        self, state: PIDState, reference: ArrayLike, measurement: ArrayLike, dt: float
    ) -> tuple[dict, Array, Array]:
        r = np.asarray(reference, dtype=float)
        y = np.asarray(measurement, dtype=float)
        e = r - y
        sig = y if self.derivative_on == "measurement" else e
        sign = -1.0 if self.derivative_on == "measurement" else 1.0
        started = state.started
        prev_f = np.where(started, state.filtered, sig)
        alpha = 1.0 if self.tf == 0 else -np.expm1(-dt / self.tf)
        filt = prev_f + alpha * (sig - prev_f)
        deriv = sign * (filt - prev_f) / dt
        t1, t2, t3 = self._tau(e)
        kp = state.kp + t1
        ki = state.ki + t2
        kd = state.kd + t3
        base = kp * e + kd * deriv
        z_new = state.integral + e * dt
        u_try = base + ki * z_new
        wind = ((u_try > self.u_max) & (e > 0)) | ((u_try < self.u_min) & (e < 0))
        z = np.where(wind, state.integral, z_new)
        # output from the integral *before* this sample (rectangle rule, causal)
        u = np.clip(base + ki * state.integral, self.u_min, self.u_max)
        fields = dict(
            integral=z,
            filtered=filt,
            started=np.ones_like(started, dtype=bool) | started,
            kp_eff=np.broadcast_to(kp, e.shape).astype(float),
            ki_eff=np.broadcast_to(ki, e.shape).astype(float),
            kd_eff=np.broadcast_to(kd, e.shape).astype(float),
            output=u,
        )
        return fields, e, u

    def step(
        self, state: PIDState, reference: ArrayLike, measurement: ArrayLike, dt: float
    ) -> tuple[PIDState, Array]:
        """Advance one sample.

        Parameters
        ----------
        state : PIDState
            From :meth:`init_state` or a previous step.
        reference, measurement : array_like, shape batch_shape
            Set point ``r`` and measured ``y`` (same unit, e.g. m).
        dt : float
            Sample period, s (> 0).

        Returns
        -------
        state : PIDState
            The advanced state.
        output : ndarray, shape batch_shape
            Saturated controller output ``u``.
        """
        dt = require_positive("dt", dt)
        fields, _, u = self._law(state, reference, measurement, dt)
        return state._replace(**fields), u

    def bumpless(
        self, state: PIDState, reference: ArrayLike, measurement: ArrayLike, output: ArrayLike
    ) -> PIDState:
        """Reset ``state`` so the next output continues from ``output`` without a bump.

        The derivative filter restarts at the current signal (no derivative kick) and the
        integral is set so that ``(k_p+τ_1)·e + (k_i+τ_2)·z = output`` (where
        ``k_i + τ_2 = 0`` the integral is zeroed). Use it after a gain change, a
        switch from manual, or a reset.

        Parameters
        ----------
        state : PIDState
            Current state (its gains are kept).
        reference, measurement : array_like, shape batch_shape
            Current set point and measurement.
        output : array_like, shape batch_shape
            Output to continue from (e.g. the last applied command).

        Returns
        -------
        PIDState
            The reset state.
        """
        r = np.asarray(reference, dtype=float)
        y = np.asarray(measurement, dtype=float)
        e = r - y
        t1, t2, _ = self._tau(e)
        kp = state.kp + t1
        ki = state.ki + t2
        u0 = np.clip(np.asarray(output, dtype=float), self.u_min, self.u_max)
        safe = np.where(ki > 0, ki, 1.0)
        z = np.where(ki > 0, (u0 - kp * e) / safe, 0.0)
        sig = y if self.derivative_on == "measurement" else e
        z = np.broadcast_to(z, e.shape).astype(float)
        return state._replace(
            integral=z,
            filtered=np.broadcast_to(sig, e.shape).astype(float),
            started=np.ones(e.shape, bool),
            output=np.broadcast_to(u0, e.shape).astype(float),
        )


@dataclass(frozen=True, eq=False)
class NPID(PID):
    """Non-linear PID of Eq 23–24: gains ``k + τ_ni(e)``, ``τ_ni = cosh(w_i·e)``.

    Parameters
    ----------
    kp, ki, kd, tf, u_min, u_max, derivative_on
        As for :class:`PID`.
    w1, w2, w3 : float or array_like
        Fixed weights of the non-linear terms (>= 0), 1/error unit (1/m).
    v1, v2, v3 : float or array_like
        Scales of the non-linear terms (>= 0), in the unit of ``kp``, ``ki``, ``kd``;
        1 is Eq 24 as printed (see the module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> from magcarrier import NPID
    >>> npid = NPID(kp=2.0, w1=1.0)
    >>> _, u = npid.step(npid.init_state(), reference=1.0, measurement=0.0, dt=0.1)
    >>> bool(np.isclose(u, (2.0 + np.cosh(1.0)) * 1.0))  # (kp + cosh(w1·e))·e for e = 1
    True
    """

    w1: ArrayLike = 0.0
    w2: ArrayLike = 0.0
    w3: ArrayLike = 0.0
    v1: ArrayLike = 1.0
    v2: ArrayLike = 1.0
    v3: ArrayLike = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("w1", "w2", "w3", "v1", "v2", "v3"):
            require_positive_array(name, getattr(self, name), allow_zero=True)

    def _tau(self, e: Array) -> tuple[Array, Array, Array]:
        out = []
        with np.errstate(over="ignore"):  # a diverging loop gives inf gains, not a warning
            for w, v in ((self.w1, self.v1), (self.w2, self.v2), (self.w3, self.v3)):
                out.append(np.asarray(v, float) * np.cosh(np.asarray(w, float) * e))
        return out[0], out[1], out[2]


@dataclass(frozen=True, eq=False)
class ANPID(NPID):
    """Adaptive NPID: ``k_p, k_i, k_d`` adapt by the MIT rule (Eq 25–34).

    Parameters
    ----------
    kp, ki, kd : float or array_like
        *Initial* linear gains (>= 0).
    tf, u_min, u_max, derivative_on, w1, w2, w3, v1, v2, v3
        As for :class:`NPID`.
    gamma1, gamma2, gamma3 : float or array_like
        Adaptation rates of ``k_p, k_i, k_d`` (>= 0).
    km : float
        DC gain ``K_m`` of the reference model (> 0; 1 for position tracking).
    tm : float
        Time constant ``T_m`` of the reference model, s (> 0).
    plant_gain : float
        ``K`` in Eq 31 (> 0); only rescales the γ_i.
    gain_min, gain_max : float
        Projection bounds of the adapted gains (``0 <= gain_min < gain_max``).
    adaptation : {"mit", "normalized"}
        ``"mit"``: the paper's MIT rule (Eq 32–34); ``"normalized"``: the normalised MIT
        rule (see the module docstring), stable for any signal amplitude.
    alpha : float
        Regulariser ``α`` of the normalised rule, unit of ``σ_p²`` (m² for ``K = 1``),
        > 0; ignored by ``"mit"``. Below ``|σ_p| ≈ sqrt(α)`` the adaptation fades out
        (it acts as a soft dead zone against measurement noise).

    Examples
    --------
    >>> from magcarrier import ANPID
    >>> anpid = ANPID(kp=2.0, gamma1=1.0, tm=0.5)
    >>> state = anpid.init_state()
    >>> for _ in range(3):
    ...     state, u = anpid.step(state, reference=1.0, measurement=0.0, dt=0.1)
    >>> bool(state.kp > 2.0)  # the MIT rule raised kp while the output lags the model
    True
    """

    gamma1: ArrayLike = 0.0
    gamma2: ArrayLike = 0.0
    gamma3: ArrayLike = 0.0
    km: float = 1.0
    tm: float = 0.5
    plant_gain: float = 1.0
    gain_min: float = 0.0
    gain_max: float = np.inf
    adaptation: Literal["mit", "normalized"] = "mit"
    alpha: float = 1e-12

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("gamma1", "gamma2", "gamma3"):
            require_positive_array(name, getattr(self, name), allow_zero=True)
        require(
            self.adaptation in ("mit", "normalized"),
            "adaptation",
            self.adaptation,
            "'mit' or 'normalized'",
        )
        require_positive_array("alpha", self.alpha)
        require_positive_array("km", self.km)
        require_positive_array("tm", self.tm)
        require_positive_array("plant_gain", self.plant_gain)
        require_positive_array("gain_min", self.gain_min, allow_zero=True)
        require(
            not np.isnan(self.gain_max) and self.gain_max > self.gain_min,
            "gain_max",
            self.gain_max,
            f"> gain_min ({self.gain_min})",
        )

    def init_state(self, batch_shape: int | tuple[int, ...] = ()) -> ANPIDState:
        """Return the initial state for ``batch_shape`` runs (gains at their initial values)."""
        base = super().init_state(batch_shape)
        z = np.zeros(base.integral.shape)
        return ANPIDState(*base, z.copy(), z.copy(), z.copy(), z.copy())

    def step(
        self, state: ANPIDState, reference: ArrayLike, measurement: ArrayLike, dt: float
    ) -> tuple[ANPIDState, Array]:
        """Advance one sample: NPID output with the current gains, then adapt them.

        Parameters and returns as for :meth:`PID.step`; the returned state also holds
        ``model`` (``y_m``), ``model_error`` (``e_m``) and the adapted ``kp, ki, kd``.
        """
        dt = require_positive("dt", dt)
        fields, e, u = self._law(state, reference, measurement, dt)
        r = np.asarray(reference, dtype=float)
        y = np.asarray(measurement, dtype=float)
        started = state.started
        ym = np.where(started, state.model, y)
        sp = np.where(started, state.sens_p, 0.0)
        si = np.where(started, state.sens_i, 0.0)
        em = y - ym
        k2 = self.plant_gain**2
        sd = (k2 * e - sp) / self.tm
        if self.adaptation == "normalized":
            al = float(self.alpha)
            a_p, a_i, a_d = al, al * self.tm**2, al / self.tm**2
        else:
            a_p = a_i = a_d = None
        lo, hi = self.gain_min, self.gain_max
        kp = np.clip(_mit(state.kp, self.gamma1, em, sp, dt, a_p), lo, hi)
        ki = np.clip(_mit(state.ki, self.gamma2, em, si, dt, a_i), lo, hi)
        kd = np.clip(_mit(state.kd, self.gamma3, em, sd, dt, a_d), lo, hi)
        # exact ZOH updates of the model, σ_p and its integral σ_i
        a = np.exp(-dt / self.tm)
        target = k2 * e
        si_new = si + target * dt + (sp - target) * self.tm * (1.0 - a)
        sp_new = first_order_lag_step(sp, e, dt, self.tm, k2)
        ym_new = first_order_lag_step(ym, r, dt, self.tm, self.km)
        new = state._replace(
            **fields,
            kp=kp,
            ki=ki,
            kd=kd,
            model=np.broadcast_to(ym_new, e.shape).astype(float),
            sens_p=np.broadcast_to(sp_new, e.shape).astype(float),
            sens_i=np.broadcast_to(si_new, e.shape).astype(float),
            model_error=np.broadcast_to(em, e.shape).astype(float),
        )
        return new, u


Controller = PID | NPID | ANPID
"""Any of the three controllers (they share ``init_state``/``step``/``bumpless``)."""
