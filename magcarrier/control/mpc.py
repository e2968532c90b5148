"""Model-predictive per-axis controller (MPC) on the PID / NPID / A-NPID interface.

:class:`MPC` is a frozen parameter dataclass like :class:`~magcarrier.control.controllers.PID`:
``init_state(batch_shape)`` returns an explicit :class:`MPCState` and
``step(state, reference, measurement, dt) -> (state, output)`` advances it by one camera
frame. ``reference``/``measurement`` have shape ``batch_shape`` (m); the output has the
unit of the allocation mode (A in ``"paper"`` mode, N in ``"force"`` mode), so the
simulator, the sweep and the rig loop use it unchanged. Build it for a system with
:meth:`MPC.for_system`.

Prediction model (per axis, one camera frame ``h`` per step)
-------------------------------------------------------------
The particle is overdamped (``m/c`` ≈ 0.5 ms ≪ ``h`` = 33 ms), so over a frame with the
command ``u`` held its position moves by ``h·(g·u + d)``: ``g`` is the velocity per unit
of output (``a·b/c`` in (m/s)/A for the paper's reading, ``1/c`` in (m/s)/N for a force
command) and ``d`` (m/s) an unknown, slowly varying velocity disturbance (meniscus,
force-model mismatch) estimated by an observer. The actuation enters through the
constraints: a coil only pulls and its force grows as ``I²``, so along each axis the
reachable force at the particle's position is the single-coil pull at the current cap,
``[-f_-(x)·I_cap², f_+(x)·I_cap²]`` with ``f_±`` from
:meth:`ActuationMap.unit_force <magcarrier.physics.actuation.ActuationMap.unit_force>`
(evaluated at the predicted position, held over the horizon) and
``I_cap = i_max · max_duty`` (the drivers' current limit 0–2 A times the firmware's duty
cap, current taken proportional to duty). Without a map (paper mode) the bound is
``±u_max``. The allocation (:mod:`magcarrier.control.allocation`) turns the per-axis
force into the two driven coils' currents, so the command the MPC plans is what the
coils deliver.

Latency: the measurement at frame ``k`` shows the position of frame ``k - L``
(``latency_frames``). The controller keeps the ``L`` commands it sent since and
predicts the present position from the delayed one (a Smith-predictor-like
propagation inside the model), then plans from there.

Observer: a two-state predictor-form Luenberger observer on ``(position, d)`` with both
poles at ``ρ = exp(-h/T_obs)`` (gains ``l_1 = 2(1-ρ)``, ``l_2 = (1-ρ)²``) gives
offset-free tracking under constant disturbances (Pannocchia & Rawlings 2003).

Start-up (``startup``): the observer needs about ``T_obs`` to learn ``d``, and a disturbance
that is there from the first frame (the wall meniscus pulls the particle at ~250 µm/s
where the Fig 15 wall test starts) then drives the particle away for that long: started
from ``d = 0`` the MPC deviates 44 µm there, peaking at ``t ≈ T_obs``, against 1.5 µm with
the meniscus off. So the estimate is initialised:

* ``"frames"`` (default): over the first ``startup_frames`` measured frames ``d`` is the
  least-squares slope of the measured positions minus the displacement the model
  predicts from the commands sent, ``y_f - h·g·Σ_{j<f} u_j = p_0 + d·t_f`` (a line with
  intercept through the residuals; the position estimate is its value at the frame).
  For a constant ``d`` and white noise this is the minimum-variance unbiased estimate
  from those frames (its spread falls as ``n^{-3/2}``, where the fixed-gain observer's
  error decays only as ``ρ^n``); the observer then continues from it. The control runs
  meanwhile (no held command); the frames shown during the first ``L`` steps are from
  before the first command (in the simulator, repeats of the first frame) and are left
  out, and until two frames are in, ``d`` is the prior below (0 without a model). So it
  cannot act on ``d`` during the first ``L + 1`` frames: at the wall start the meniscus
  moves the particle ~16 µm meanwhile, about the PID's deviation there. Its price is the
  noise of a line through few frames (~40 µm/s from two frames with 1 µm noise): with
  the meniscus off the deviation in the first second is 2.3 µm, 1.0 µm from ``d = 0``
  (nominal paper plant, 5 seeds);
* ``"model"``: ``d`` starts at the model's meniscus velocity at the first measured
  position, ``F_men(y)/c`` (``meniscus`` and ``particle``: its apparent weight and drag),
  then the observer runs as usual; exact only when the model's meniscus is;
* ``"model+frames"``: that prior until the fit has two frames, then the fit;
* ``"zero"``: ``d = 0`` at the start (the observer alone).

``"frames"`` is the default because it needs no model of the disturbance; the MPC
comparison (:mod:`magcarrier.experiments.mpc_comparison`) measures the four at the wall
start over plant draws and uses ``"model+frames"`` there.

Optimal-control problem (one per run and axis, solved every frame)
------------------------------------------------------------------
With the reference extrapolated at its current velocity, ``r_{k+i} = r_k + i·h·v_r``,
the planned commands ``u_0 … u_{N-1}`` minimise

``Σ_{i=1..N} ((p_{k+i} - r_{k+i})/ℓ)² + λ_u Σ (δ_i/ℓ)² + λ_Δ Σ ((δ_i - δ_{i-1})/ℓ)²``

with ``δ_i = h·g·u_i`` the displacement the command ``u_i`` produces over a frame,
subject to the box bounds above (``ℓ = length_scale``; ``δ_{-1}`` from the last
command). Only ``u_0`` is applied. Weighting the commands through the displacement
they produce makes the weights independent of the plant's strength: the same
``λ_u, λ_Δ`` give the same closed loop on the paper's plant (2 A move the particle by
metres per second) and on the physical-core-factor model (hundreds of times weaker),
as long as the bounds are not reached. For a still reference and an unbounded command
the infinite-horizon closed-loop pole is ``λ_u/(P + λ_u)``, ``P = (1 + sqrt(1 + 4λ_u))/2``
(``λ_Δ = 0``): ``λ_u = 8.5`` is a time constant of 3 frames. Positions are linear in
the commands, so this is a box-constrained QP with a constant Hessian.

Solver: OSQP (``osqp`` on PyPI, the operator-splitting QP solver of Stellato et al.
2020). Chosen over CasADi/acados/do-mpc because the problem is a convex QP whose
matrices never change (only the linear term and the bounds do): OSQP factorises the
KKT matrix once, warm-starts from the shifted previous plan, has a per-solve time
limit (``time_limit``) and returns a status we can act on; it is a small, actively
maintained C library with wheels for every platform, no code generation or compiler
step (acados), and no symbolic layer to pay for (CasADi, do-mpc). All runs and axes of
a batch are stacked into one block-diagonal QP (one solve per frame); solution
polishing makes each block's solution the exact optimum of its own QP, so a batch
equals its single runs to the solver's polishing accuracy.

Fallback: when OSQP does not return ``solved`` (time limit, iteration limit, numerical
trouble) or returns a non-finite solution, the command is the previous plan shifted by
one frame and clipped to the present bounds (the standard MPC fallback: a plan that was
feasible, with zeros appended, so after ``N`` failed frames the coils are off). The
state records it: ``fallback`` (this frame) and ``fallbacks`` (count since start), per
run and axis, and ``solve_time`` (s). The rig dataset can log them like the gains.

The state also carries the gain fields every controller state has (``kp, ki, kd`` and
``*_eff``), filled with NaN: an MPC has no gains, and the simulator and the rig loop log
those fields for every controller.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.validation import (
    require,
    require_in_range,
    require_int,
    require_positive,
)

if TYPE_CHECKING:  # pragma: no cover
    from magcarrier.control.disturbances import Meniscus, Sampling
    from magcarrier.control.simulator import System
    from magcarrier.physics.actuation import ActuationMap
    from magcarrier.physics.particle import Particle

__all__ = ["DEFAULT_WEIGHTS", "MPC", "STARTUPS", "MPCState", "observer_gains"]

Array = NDArray[np.float64]

DEFAULT_WEIGHTS = (1.0, 3.0)
"""Default ``(λ_u, λ_Δ)``. Chosen on the paper plant with the meniscus and 1 µm noise (Fig 8
path at 1 mm/s and 250 µm/s, Fig 15 wall path at 250 µm/s, 3 seeds) among
``λ_u ∈ {0.1, 0.3, 1, 3}``, ``λ_Δ ∈ {1, 3, 10, 30}``: the steady-state error is
0.42–0.54 µm for all of them (the noise floor), the ISE grows with ``λ_Δ``; (1, 3)
keeps the ISE within 20 % of the smallest while smoothing the commands. An observer
time of 1 s instead of 0.3 s raised the steady-state error to 9–35 µm."""


STARTUPS = ("frames", "model", "model+frames", "zero")
"""How the disturbance estimate starts (see the module docstring, *Start-up*)."""


def observer_gains(dt: float, time_constant: float) -> tuple[float, float]:
    """Gains ``(l_1, l_2)`` of the position/disturbance observer, both poles at ``exp(-dt/T)``.

    Parameters
    ----------
    dt : float
        Frame period, s (> 0).
    time_constant : float
        Observer time constant ``T_obs``, s (> 0).

    Returns
    -------
    l1, l2 : float
        ``2(1-ρ)`` and ``(1-ρ)²`` with ``ρ = exp(-dt/T_obs)``: the error dynamics
        ``[[1-l1, dt], [-l2/dt, 1]]`` have the double eigenvalue ``ρ``.
    """
    rho = math.exp(-require_positive("dt", dt) / require_positive("time_constant", time_constant))
    return 2.0 * (1.0 - rho), (1.0 - rho) ** 2


class _QP:
    """The stacked OSQP problem of a batch (built at the first step, mutable)."""

    def __init__(self, mpc: MPC, m: int, dt: float) -> None:
        import osqp
        import scipy.sparse as sp

        n = mpc.horizon
        self.n, self.m, self.dt = n, m, dt
        # x = δ/ℓ, the displacement per frame in units of ℓ, is the command unit of the QP
        self.u_ref = mpc.length_scale / (dt * mpc.gain)
        # Decision variables z_i = Σ_{j<i} x_j (i = 1..N), the planned displacement in units
        # of ℓ: the tracking cost is then diagonal and the Hessian well conditioned
        # (with the commands x as variables it holds SᵀS, S lower-triangular ones, whose
        # condition number grows as N²). The commands are x = D z, bounded.
        d = np.eye(n) - np.eye(n, k=-1)
        dd = d @ d
        h = 2.0 * (np.eye(n) + mpc.input_weight * d.T @ d + mpc.rate_weight * dd.T @ dd)
        self.rate_row = dd[0].copy()  # (DD)ᵀe₁ = first row of DD
        self.steps = np.arange(1, n + 1, dtype=float)  # i = 1..N
        p = sp.triu(sp.kron(sp.identity(m, format="csc"), sp.csc_matrix(h)), format="csc")
        a = sp.kron(sp.identity(m, format="csc"), sp.csc_matrix(d), format="csc")
        self.solver = osqp.OSQP()
        self.solver.setup(
            P=p,
            q=np.zeros(m * n),
            A=a,
            l=-np.ones(m * n),
            u=np.ones(m * n),
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=mpc.tolerance,
            eps_rel=mpc.tolerance,
            max_iter=mpc.max_iter,
            time_limit=mpc.time_limit if math.isfinite(mpc.time_limit) else 1e10,
            adaptive_rho_interval=25,  # iteration-based (not time-based): deterministic
        )
        self.solved = osqp.SolverStatus.OSQP_SOLVED


class MPCState(NamedTuple):
    """State of :class:`MPC`; every array field has shape ``batch_shape`` unless noted.

    ``kp … kd_eff`` are NaN (see the module docstring); ``started`` is False until the
    first sample; ``est`` the observer's position estimate of the frame the next
    measurement will show (m); ``dist`` the estimated velocity disturbance ``d`` (m/s);
    ``steps`` the steps taken since the start; ``fit`` the start-up fit's running values,
    shape ``(6, *batch_shape)``: the time of the last frame it used (s), the model's
    displacement from the commands up to the next frame (m), and the sums ``Σt, Σt², Σr,
    Σt·r`` over its frames (s, s², m, m·s);
    ``past`` the last ``L`` commands, oldest first, shape ``(L, *batch_shape)``; ``ref``
    the last reference (m); ``plan`` the last plan (output unit), shape
    ``(N, *batch_shape)``; ``output`` the last command; ``fallback`` whether this
    frame's command is the fallback; ``fallbacks`` how many frames fell back;
    ``solve_time`` the last solve's wall time (s, one value for the batch); ``qp`` the
    solver (None until the first step).
    """

    kp: Array
    ki: Array
    kd: Array
    kp_eff: Array
    ki_eff: Array
    kd_eff: Array
    started: NDArray[np.bool_]
    est: Array
    dist: Array
    steps: NDArray[np.int64]
    fit: Array
    past: Array
    ref: Array
    plan: Array
    output: Array
    fallback: NDArray[np.bool_]
    fallbacks: NDArray[np.int64]
    solve_time: float
    qp: Any


@dataclass(frozen=True, eq=False)
class MPC:
    """Model-predictive controller of the overdamped particle (see the module docstring).

    Parameters
    ----------
    gain : float
        ``g``: particle velocity per unit of output, (m/s)/A in ``"paper"`` mode or
        (m/s)/N in ``"force"`` mode (> 0). :meth:`for_system` sets it from the model.
    u_max : float
        Output bound ``±u_max`` (A or N, > 0, finite) when there is no actuation map
        (with one, the bounds come from the map).
    horizon : int
        Prediction horizon ``N``, frames (1–100); default 15 (0.5 s at 30 fps, about
        twice the closed-loop time constant the default weights give).
    length_scale : float
        ``ℓ``, the unit of errors and per-frame displacements in the cost, m (> 0);
        default 10 µm (only the QP's scaling depends on it).
    input_weight : float
        ``λ_u`` (>= 0), weight of the per-frame displacement the command produces,
        relative to the tracking error; default see :data:`DEFAULT_WEIGHTS`.
    rate_weight : float
        ``λ_Δ`` (>= 0), weight of its change from frame to frame (smooths the currents
        against the measurement noise, does not penalise a constant speed); default
        see :data:`DEFAULT_WEIGHTS`.
    latency_frames : int
        Camera latency ``L`` in the model, frames (0–10); default 1 (the simulator's and
        the rig's processing delay).
    observer_time : float
        ``T_obs``: time constant of the disturbance observer, s (> 0); default 0.3 s.
    startup : {"frames", "model", "model+frames", "zero"}
        How the disturbance estimate starts (module docstring, *Start-up*); default
        ``"frames"``: needs no model of the disturbance.
    startup_frames : int
        Measured frames of the start-up fit (2–1000); default 9 (0.3 s at 30 fps, the
        default ``T_obs``: by then the fit's spread from 1 µm noise is ~4 µm/s).
    meniscus : Meniscus, optional
        The model's meniscus, for the ``"model"`` start-ups (with ``particle``: the
        meniscus force on it over its drag is the velocity disturbance; the batch's
        last axis must be the x/y axis, size 2).
    actuation : ActuationMap, optional
        Per-coil force map; with ``particle``, the per-axis bounds are the single-coil
        pulls at the predicted position (``"force"`` mode; the batch's last axis must be
        the x/y axis, size 2).
    particle : Particle, optional
        The model particle (its ``magnetic_coefficient``; its apparent weight and drag
        for ``meniscus``), with ``actuation`` or ``meniscus``.
    i_max : float
        Drivers' current limit, A (> 0); default 2 A.
    current_output : bool
        With a map: plan forces but output the signed current of the coil on the force's
        side, ``sign(F)·sqrt(|F|/f_±(x))`` (A), for the ``"paper"`` allocation (which
        drives that coil with ``|u|``) on a plant whose force grows as ``I²`` (the rig's
        full model). :meth:`for_system` sets it for a paper-mode system with a map.
    max_duty : float
        Firmware duty cap, in (0, 1]; the current cap is ``i_max·max_duty``.
    time_limit : float
        OSQP time limit per solve, s (> 0; ``inf``: none); default 3 ms (the rig loop's
        budget is 5 ms). Offline studies pass ``inf`` so that the machine's load cannot
        change a result (a time-limited solve is not reproducible).
    max_iter : int
        OSQP iteration limit (>= 10); default 400.
    tolerance : float
        OSQP absolute and relative tolerance on the normalised problem (> 0); default 1e-5.
    """

    gain: float
    u_max: float = 2.0
    horizon: int = 15
    length_scale: float = 10e-6
    input_weight: float = DEFAULT_WEIGHTS[0]
    rate_weight: float = DEFAULT_WEIGHTS[1]
    latency_frames: int = 1
    observer_time: float = 0.3
    startup: str = "frames"
    startup_frames: int = 9
    meniscus: Meniscus | None = None
    actuation: ActuationMap | None = field(default=None, repr=False)
    particle: Particle | None = field(default=None, repr=False)
    i_max: float = 2.0
    max_duty: float = 1.0
    current_output: bool = False
    time_limit: float = 3e-3
    max_iter: int = 400
    tolerance: float = 1e-5

    def __post_init__(self) -> None:
        require_positive("gain", self.gain)
        require_positive("u_max", self.u_max)
        require(math.isfinite(self.u_max), "u_max", self.u_max, "finite (> 0)")
        require_int("horizon", self.horizon, minimum=1, maximum=100)
        require_positive("length_scale", self.length_scale)
        require_positive("input_weight", self.input_weight, allow_zero=True)
        require_positive("rate_weight", self.rate_weight, allow_zero=True)
        require_int("latency_frames", self.latency_frames, minimum=0, maximum=10)
        require_positive("observer_time", self.observer_time)
        require(self.startup in STARTUPS, "startup", self.startup, f"one of {STARTUPS}")
        require_int("startup_frames", self.startup_frames, minimum=2, maximum=1000)
        require(
            self.meniscus is not None or not self.startup.startswith("model"),
            "meniscus",
            self.meniscus,
            f"a Meniscus for startup={self.startup!r}",
        )
        require(
            (self.particle is not None)
            == (self.actuation is not None or self.meniscus is not None),
            "particle",
            self.particle,
            "given together with actuation or meniscus (with one of them, not without)",
        )
        require_positive("i_max", self.i_max)
        require_in_range("max_duty", self.max_duty, 0.0, 1.0, lo_open=True)
        require(
            not self.current_output or self.actuation is not None,
            "current_output",
            self.current_output,
            "False without an actuation map",
        )
        require(
            not math.isnan(self.time_limit) and self.time_limit > 0,
            "time_limit",
            self.time_limit,
            "> 0 s (inf: none)",
        )
        require_int("max_iter", self.max_iter, minimum=10)
        require_positive("tolerance", self.tolerance)

    # ------------------------------------------------------------------ construction
    @classmethod
    def for_system(cls, system: System, sampling: Sampling | None = None, **params: Any) -> MPC:
        """An MPC whose model is ``system``'s controller model.

        Parameters
        ----------
        system : System
            ``"paper"`` mode without a map (the paper plant, force ∝ I): ``g = a·b/c``
            ((m/s)/A), bounds ``±i_max·max_duty``; with a map (the full model):
            forces planned on the map, currents output (``current_output``);
            ``"force"`` mode: ``g = 1/c`` ((m/s)/N) and, with an actuation map, the
            position-dependent single-coil bounds.
        sampling : Sampling, optional
            Its ``latency_frames`` becomes the model's latency (default 1 frame).
        **params
            Any other :class:`MPC` field (horizon, weights, ``max_duty`` …); with a
            ``meniscus``, the particle is the system's model particle.

        Returns
        -------
        MPC
        """
        kw: dict[str, Any] = {"i_max": system.i_max}
        if sampling is not None:
            kw["latency_frames"] = sampling.latency_frames
        kw.update(params)
        duty = float(kw.get("max_duty", 1.0))
        kw.setdefault("gain", 1.0 / system.output_scale)
        kw.setdefault("u_max", system.output_limit * (duty if system.mode == "paper" else duty**2))
        if kw.get("meniscus") is not None:
            kw.setdefault("particle", system.model_particle)
        if system.actuation is not None and (
            system.mode == "force" or kw.get("current_output", True)
        ):
            # plan forces on the map; in paper mode output the matching current (force ∝ I²)
            kw.setdefault("actuation", system.actuation)
            kw.setdefault("particle", system.model_particle)
            if system.mode == "paper":
                kw["current_output"] = True
                kw["gain"] = params.get("gain", 1.0 / system.model_particle.drag_coefficient)
                f0 = system.actuation.unit_force(np.zeros(2), system.model_particle)[0, 0]
                kw["u_max"] = params.get("u_max", float(f0) * (kw["i_max"] * duty) ** 2)
        return cls(**kw)

    # ------------------------------------------------------------------ interface
    def init_state(self, batch_shape: int | tuple[int, ...] = ()) -> MPCState:
        """Initial state for ``batch_shape`` runs (not started, no plan, no solver yet)."""
        shape = (batch_shape,) if isinstance(batch_shape, int | np.integer) else tuple(batch_shape)
        if self.actuation is not None or self.meniscus is not None:
            require(
                len(shape) >= 1 and shape[-1] == 2,
                "batch_shape",
                shape,
                "a shape ending in the x/y axis (size 2) with an actuation map or a meniscus",
            )
        z = np.zeros(shape)
        nan = np.full(shape, np.nan)
        return MPCState(
            *(nan.copy() for _ in range(6)),
            started=np.zeros(shape, bool),
            est=z.copy(),
            dist=z.copy(),
            steps=np.zeros(shape, np.int64),
            fit=np.zeros((6, *shape)),
            past=np.zeros((self.latency_frames, *shape)),
            ref=z.copy(),
            plan=np.zeros((self.horizon, *shape)),
            output=z.copy(),
            fallback=np.zeros(shape, bool),
            fallbacks=np.zeros(shape, np.int64),
            solve_time=0.0,
            qp=None,
        )

    def bounds(self, position: ArrayLike) -> tuple[Array, Array]:
        """Per-axis command bounds at ``position`` (output unit).

        Parameters
        ----------
        position : array_like, shape (..., 2) with a map, any shape without
            Particle position, m.

        Returns
        -------
        lower, upper : ndarray, shape of ``position``
            ``-u_max, u_max`` without a map; otherwise the single-coil pulls at the
            current cap (``lower <= 0 <= upper``).
        """
        p = np.asarray(position, dtype=float)
        if self.actuation is None:
            return np.full(p.shape, -self.u_max), np.full(p.shape, self.u_max)
        cap2 = (self.i_max * self.max_duty) ** 2
        half = float(self.actuation.half_width)
        q = np.clip(p, -half, half)  # outside the map: its edge
        uf = np.asarray(self.actuation.unit_force(q, self.particle), dtype=float)  # (..., 4, 2)
        upper = np.maximum(np.stack([uf[..., 0, 0], uf[..., 2, 1]], axis=-1), 0.0) * cap2
        lower = np.minimum(np.stack([uf[..., 1, 0], uf[..., 3, 1]], axis=-1), 0.0) * cap2
        return lower, upper

    def step(
        self, state: MPCState, reference: ArrayLike, measurement: ArrayLike, dt: float
    ) -> tuple[MPCState, Array]:
        """Advance one frame: observer update, prediction over the latency, QP, command.

        Parameters
        ----------
        state : MPCState
            From :meth:`init_state` or a previous step.
        reference, measurement : array_like, shape batch_shape
            Set point ``r`` and the (delayed) measured position ``y``, m.
        dt : float
            Frame period, s (> 0). The QP is built for the first step's ``dt``; later
            steps use their own ``dt`` in the observer.

        Returns
        -------
        state : MPCState
        output : ndarray, shape batch_shape
            Command (A or N), within :meth:`bounds`.
        """
        dt = require_positive("dt", dt)
        r = np.broadcast_to(np.asarray(reference, dtype=float), state.est.shape)
        y = np.broadcast_to(np.asarray(measurement, dtype=float), state.est.shape)
        shape = state.est.shape
        g, lag = self.gain, self.latency_frames
        qp = state.qp
        if qp is None:
            qp = _QP(self, int(np.prod(shape, dtype=int)), dt)
        started = state.started
        est = np.where(started, state.est, y)
        dist = np.where(started, state.dist, self._prior(y))
        steps = np.where(started, state.steps, 0)
        fit = np.where(started, state.fit, 0.0)
        past = np.where(started, state.past, 0.0)
        ref_prev = np.where(started, state.ref, r)
        u_prev = np.where(started, state.output, 0.0)
        l1, l2 = observer_gains(dt, self.observer_time)
        innov = y - est
        seen = est + l1 * innov  # position of the frame y shows
        dist_new = dist + l2 * innov / dt
        dist_seen = dist  # d over the frame since then (predictor form: the previous estimate)
        if self.startup.endswith("frames"):
            fit, seen, dist_new, dist_seen = self._startup_fit(
                fit, steps, y, seen, dist, dist_new, dt
            )
        if lag:
            p_now = seen + dt * (g * past.sum(axis=0) + lag * dist_new)
        else:
            p_now = seen
        v_ref = (r - ref_prev) / dt
        lower, upper = self.bounds(p_now)
        lo_n, hi_n = lower / qp.u_ref, upper / qp.u_ref
        # linear term of the stacked QP: 2(a·c - λ_Δ (DD)ᵀe₁ u_prev), c_i = (e0 + i·h·(d - v_r))/ℓ
        h = qp.dt
        e0 = (p_now - r).reshape(-1)
        drift = (dist_new - v_ref).reshape(-1)
        c = (e0[:, None] + qp.steps[None, :] * h * drift[:, None]) / self.length_scale  # (m, N)
        q = 2.0 * c
        q -= (2.0 * self.rate_weight * (u_prev.reshape(-1) / qp.u_ref))[:, None] * qp.rate_row
        lo = np.repeat(lo_n.reshape(-1), qp.n)
        hi = np.repeat(hi_n.reshape(-1), qp.n)
        shifted = np.concatenate([state.plan[1:], np.zeros((1, *shape))], axis=0) / qp.u_ref
        warm = np.clip(shifted.reshape(qp.n, -1).T, lo_n.reshape(-1, 1), hi_n.reshape(-1, 1))
        t0 = time.perf_counter()
        qp.solver.update(q=q.reshape(-1), l=lo, u=hi)
        qp.solver.warm_start(x=np.cumsum(warm, axis=1).reshape(-1))
        res = qp.solver.solve(raise_error=False)
        solve_time = time.perf_counter() - t0
        x = None if res.x is None else np.asarray(res.x, dtype=float)
        ok = res.info.status_val == qp.solved and x is not None and bool(np.all(np.isfinite(x)))
        if ok:
            z = x.reshape(-1, qp.n)
            cmd = np.diff(z, axis=1, prepend=0.0)
            plan_mn = np.clip(cmd, lo_n.reshape(-1, 1), hi_n.reshape(-1, 1))
        else:
            plan_mn = warm
        fb = np.full(shape, not ok)
        plan = plan_mn.T.reshape(qp.n, *shape)
        plan = plan * qp.u_ref
        u = plan[0]
        # predictor-form observer: estimate of the frame the next measurement shows
        applied = past[0] if lag else u
        est_next = seen + dt * (g * applied + dist_seen)
        past_next = np.concatenate([past[1:], u[None]], axis=0) if lag else past
        if self.startup.endswith("frames"):
            # the model's displacement up to the next frame: this one's plus the command
            # applied between them (0 until the first frame of the fit)
            fit[1] = np.where(steps >= lag, fit[1] + dt * g * applied, 0.0)
        new = state._replace(
            started=np.ones(shape, bool),
            est=est_next,
            dist=dist_new,
            steps=steps + 1,
            fit=fit,
            past=past_next,
            ref=r.copy(),
            plan=plan,
            output=u,
            fallback=fb,
            fallbacks=state.fallbacks + fb,
            solve_time=solve_time,
            qp=qp,
        )
        if self.current_output:  # the current that makes the planned force (paper allocation)
            cap2 = (self.i_max * self.max_duty) ** 2
            per = np.where(u >= 0, upper, -lower) / cap2  # N/A² of the coil on u's side
            ok_f = per > 0
            mag = np.where(ok_f, np.sqrt(np.abs(u) / np.where(ok_f, per, 1.0)), 0.0)
            return new, np.sign(u) * np.minimum(mag, self.i_max * self.max_duty)
        return new, u

    def _prior(self, y: Array) -> Array | float:
        """The disturbance estimate before any frame says more: the model's meniscus
        velocity at ``y`` (``"model"`` start-ups), else 0 (m/s)."""
        if not self.startup.startswith("model"):
            return 0.0
        from magcarrier.control.disturbances import apparent_weight

        assert self.meniscus is not None and self.particle is not None  # validated
        force = self.meniscus.force(y, apparent_weight(self.particle))
        return force / self.particle.drag_coefficient

    def _startup_fit(
        self,
        fit: Array,
        steps: NDArray[np.int64],
        y: Array,
        seen: Array,
        dist: Array,
        dist_new: Array,
        dt: float,
    ) -> tuple[Array, Array, Array, Array]:
        """The start-up fit (module docstring, *Start-up*) in place of the observer's
        estimates while it lasts.

        Returns the updated ``fit`` and the position of the frame ``y`` shows, ``d`` from
        now on and ``d`` over the frame since then (the fit's line for all three once it
        has two frames; the measurement and the prior before).
        """
        fit = fit.copy()
        # frames of the fit with this one: the frames shown during the first L steps are
        # from before the first command (repeats of the first frame in the simulator)
        n = steps - self.latency_frames + 1
        t_f = np.where(n > 1, fit[0] + dt, 0.0)
        r = y - fit[1]  # the measurement less the model's displacement from the commands
        window = (n >= 1) & (n <= self.startup_frames)
        for row, v in zip(range(2, 6), (t_f, t_f * t_f, r, t_f * r), strict=True):
            fit[row] = np.where(window, fit[row] + v, fit[row])
        fit[0] = np.where(window, t_f, fit[0])
        st, stt, sr, str_ = fit[2:]
        nn = np.maximum(n, 1).astype(float)
        den = nn * stt - st * st
        line = window & (n >= 2) & (den > 0)
        slope = np.where(line, (nn * str_ - st * sr) / np.where(line, den, 1.0), 0.0)
        at_frame = (sr - slope * st) / nn + slope * t_f + fit[1]
        early = n < 2  # nothing to fit yet: the measurement and the prior
        seen = np.where(line, at_frame, np.where(early, y, seen))
        d_now = np.where(line, slope, np.where(early, dist, dist_new))
        d_seen = np.where(line, slope, dist)
        return fit, seen, d_now, d_seen

    def bumpless(
        self, state: MPCState, reference: ArrayLike, measurement: ArrayLike, output: ArrayLike
    ) -> MPCState:
        """Restart the observer at ``measurement`` and continue from ``output``.

        The disturbance estimate is set so that ``output`` holds the particle still
        (``d = -g·u``), the past commands and the plan to ``output``; the start-up is
        over (``d`` is given).
        """
        y = np.broadcast_to(np.asarray(measurement, dtype=float), state.est.shape).copy()
        u0 = np.broadcast_to(np.asarray(output, dtype=float), y.shape).astype(float)
        return state._replace(
            started=np.ones(y.shape, bool),
            est=y,
            dist=-self.gain * u0,
            steps=np.full(y.shape, self.latency_frames + self.startup_frames, np.int64),
            past=np.broadcast_to(u0, state.past.shape).copy(),
            ref=np.broadcast_to(np.asarray(reference, dtype=float), y.shape).copy(),
            plan=np.broadcast_to(u0, state.plan.shape).copy(),
            output=u0.copy(),
        )
