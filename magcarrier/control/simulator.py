"""Batch closed-loop simulator: reference → controller → allocation → plant → camera.

:func:`simulate` runs ``B`` closed loops at once with numpy, the batch being the
leading axis of every array: gain sets (controller fields of shape ``(B,)``), seeds,
force-scale mismatches or trajectories (a sequence of ``B``). A single run is the
batch of one. Every tick of the camera (``Sampling.fps``):

1. the camera samples the true position, adds measurement noise, and the controller
   receives the frame taken ``latency_frames`` ticks earlier (the first frame before
   that);
2. the per-axis controller (x and y are two more batch entries, state shape ``(B, 2)``)
   outputs a command, :func:`magcarrier.control.allocation.allocate` turns it into currents
   held over the frame;
3. the plant is advanced ``Sampling.substeps`` times with :class:`magcarrier.control.plant.ExactStep`,
   the coil force (and the meniscus force) re-evaluated at the particle's position at
   each sub-step; Brownian displacements ``sqrt(2Dh)·ξ`` are added (overdamped
   approximation, valid as ``m/c`` ≪ ``h``).

Random numbers: run ``j`` draws its measurement noise and its Brownian steps from two
streams spawned from ``numpy.random.SeedSequence(seeds[j])``, tick by tick, so a batch
equals the same runs done one by one (also when the runs differ in length). An
``int`` seed gives every run the same stream (common random numbers: gain sets are
compared on the same noise). Deterministic for fixed seeds.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.control.allocation import I_MAX, allocate
from magcarrier.control.controllers import ANPID, Controller
from magcarrier.control.disturbances import Disturbances, Mismatch, Sampling, apparent_weight
from magcarrier.control.metrics import Metrics, evaluate
from magcarrier.control.plant import ExactStep, FullPlant, PaperPlant, Plant
from magcarrier.control.run_limits import RunLimits, RunMonitor, check_budget
from magcarrier.validation import ParameterError, require, require_positive

if TYPE_CHECKING:  # pragma: no cover
    from magcarrier.physics.actuation import ActuationMap
    from magcarrier.physics.particle import Particle
    from magcarrier.planning.scene import Scene
    from magcarrier.planning.trajectory import Trajectory

__all__ = ["SimResult", "System", "default_actuation", "physical_core_factor", "simulate"]

Array = NDArray[np.float64]


@functools.lru_cache(maxsize=8)
def default_actuation(n: int = 51, core_factor: float | None = None) -> ActuationMap:
    """The paper's coil array mapped over the 10 × 10 mm reservoir (cached).

    Parameters
    ----------
    n : int
        Samples per axis of the map.
    core_factor : float, optional
        Core factor of the coils (default: :class:`magcarrier.physics.coil.Coil`'s, the paper's 100).
    """
    from magcarrier.physics.actuation import ActuationMap
    from magcarrier.physics.coil import Coil
    from magcarrier.physics.coil_array import CoilArray

    coil = Coil() if core_factor is None else Coil(core_factor=core_factor)
    return ActuationMap.build(CoilArray(coil=coil), half_width=5e-3, n=n)


def physical_core_factor() -> float:
    """Core factor estimated from the rod's demagnetisation (:class:`magcarrier.physics.iron_core.CoreModel`),
    ≈ 5.7 at 15 mm instead of the paper's 100."""
    from magcarrier.physics.iron_core import CoreModel

    return CoreModel().equivalent_core_factor()


@dataclass(frozen=True, eq=False)
class System:
    """The true plant and what the controller's allocation believes.

    Build with :meth:`build` for the usual cases.

    Parameters
    ----------
    plant : PaperPlant or FullPlant
        The truth.
    particle : Particle
        The true particle (its apparent weight drives the meniscus force).
    model_particle : Particle
        The controller's particle (allocation in ``"force"`` mode).
    actuation : ActuationMap or None
        The controller's actuation map for ``"force"`` allocation (None: constant ``a·b``).
    mode : {"force", "paper"}
        Allocation mode (:func:`magcarrier.control.allocation.allocate`).
    i_max : float
        Current limit, A.
    b : float or None
        ``b`` (T²/m) for ``"force"`` allocation without a map.

    Examples
    --------
    >>> from magcarrier import System
    >>> system = System.build("paper")  # Eq 14 plant, allocation in current
    >>> system.mode, type(system.plant).__name__, system.i_max
    ('paper', 'PaperPlant', 2.0)
    """

    plant: Plant
    particle: Particle
    model_particle: Particle
    actuation: ActuationMap | None = None
    mode: Literal["force", "paper"] = "paper"
    i_max: float = I_MAX
    b: float | None = None

    def __post_init__(self) -> None:
        require_positive("i_max", self.i_max)
        require(self.mode in ("force", "paper"), "mode", self.mode, "'force' or 'paper'")

    @property
    def output_scale(self) -> float:
        """Controller output per unit of commanded velocity (m/s), in the output's unit.

        ``"force"`` mode: the model drag ``c`` (N per m/s); ``"paper"`` mode: ``1/K`` with
        ``K = a·b/c`` of the model (A per m/s; ``b`` = the paper plant's or
        :func:`magcarrier.paper.b_constant` ``("paper")``). Gains given in *loop units*
        (``k_p`` in 1/s, ``k_i`` in 1/s², ``k_d`` dimensionless) times this scale are the
        controller's physical gains, so one gain set serves both model levels.
        """
        c = self.model_particle.drag_coefficient
        if self.mode == "force":
            return c
        b = self.plant.b if isinstance(self.plant, PaperPlant) else self._model_b
        return c / (self.model_particle.magnetic_coefficient * b)

    @property
    def _model_b(self) -> float:
        """The model's ``b`` (T²/m): :attr:`b`, default :func:`magcarrier.paper.b_constant` ``("paper")``."""
        if self.b is not None:
            return self.b
        from magcarrier.paper import b_constant

        return b_constant("paper")

    @property
    def output_limit(self) -> float:
        """Largest useful controller output: ``i_max`` (A) or the single-coil force at
        ``i_max`` at the centre (N), per the allocation mode."""
        if self.mode == "paper":
            return self.i_max
        a = self.model_particle.magnetic_coefficient
        if self.actuation is None:
            return a * self._model_b * self.i_max**2
        f = self.actuation.unit_force(np.zeros(2), self.model_particle)
        return float(f[0, 0]) * self.i_max**2

    @classmethod
    def build(
        cls,
        model: Literal["paper", "full"] = "paper",
        mode: Literal["force", "paper"] | None = None,
        *,
        particle: Particle | None = None,
        mismatch: Mismatch | None = None,
        b: float | str | None = None,
        actuation: ActuationMap | None = None,
        i_max: float = I_MAX,
        core_factor: float | None = None,
    ) -> System:
        """A system at one of the two model levels.

        Parameters
        ----------
        model : {"paper", "full"}
            ``"paper"``: :class:`PaperPlant` with the constant ``b`` (default
            :func:`magcarrier.paper.b_constant` ``("paper")``); ``"full"``: :class:`FullPlant`
            on ``actuation`` (default :func:`default_actuation`).
        mode : {"force", "paper"}, optional
            Allocation; default ``"paper"`` (output = current) for the paper model and
            ``"force"`` for the full one.
        particle : Particle, optional
            The nominal particle (default ``Particle()``).
        mismatch : Mismatch, optional
            The truth differs from the nominal model by these fractions.
        b : float or {"paper", "eq8"}, optional
            ``b`` in T²/m for the paper model (and the paper-mode allocation), or a name
            (:func:`magcarrier.paper.b_value`): ``"paper"`` = 28 T²/m (default),
            ``"eq8"`` = 18.8 T²/m (Eq 8 at 15 mm).
        actuation : ActuationMap, optional
            Map for the full model and for ``"force"`` allocation.
        i_max : float
            Current limit, A.
        core_factor : float, optional
            Coil core factor of the truth *and* the model (default the paper's 100); e.g.
            :func:`physical_core_factor` (≈ 5.7). The paper model's ``b`` scales with its
            square (``b ∝ B² ∝ μr²``).
        """
        from magcarrier.physics.particle import Particle

        nominal = particle or Particle()
        mm = mismatch or Mismatch()
        true = mm.true_particle(nominal) if not mm.is_zero else nominal
        if b is not None:
            from magcarrier.paper import b_value

            b = b_value(b)
        if model == "paper":
            if b is None:
                from magcarrier.paper import b_constant

                b = b_constant("paper")
            if core_factor is not None:
                from magcarrier.physics.coil import Coil

                b = b * (require_positive("core_factor", core_factor) / Coil().core_factor) ** 2
            plant: Plant = PaperPlant.from_particle(true, b, force_scale=mm.force_scale)
            mode = mode or "paper"
            act = actuation
        elif model == "full":
            if core_factor is not None:
                require_positive("core_factor", core_factor)
            act = actuation or default_actuation(core_factor=core_factor)
            plant = FullPlant(act, true, force_scale=mm.force_scale)
            mode = mode or "force"
        else:
            raise ParameterError("model", model, "'paper' or 'full'")
        return cls(plant, true, nominal, act, mode, i_max, b)


@dataclass(frozen=True, eq=False)
class SimResult:
    """Logged batch run, SI; ``n`` ticks, ``B`` runs.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Tick times, s.
    pos, vel : ndarray, shape (n, B, 2)
        True position (m) and velocity (m/s) at the ticks.
    meas : ndarray, shape (n, B, 2)
        Measurement the controller used at each tick (noisy, delayed), m.
    ref : ndarray, shape (n, B, 2)
        Reference position, m.
    command : ndarray, shape (n, B, 2)
        Controller output (A or N, per the allocation mode).
    currents : ndarray, shape (n, B, 4)
        Coil currents, A.
    gains : dict of str to ndarray, shape (n, B, 2)
        ``kp, ki, kd`` (linear, adapted for A-NPID) and ``kp_eff, ki_eff, kd_eff``
        (with the τ_ni terms), logged per tick and axis.
    model_error : ndarray, shape (n, B, 2) or None
        A-NPID's ``e_m``; None for other controllers.
    goal : ndarray, shape (B, 2)
        Each run's goal (end of its reference), m.
    t_end : ndarray, shape (B,)
        End of each run's evaluation window (reference end + settling), s.
    i_max : float
        Current limit, A.
    info : dict
        Sampling settings and ``diverged`` (B,) bool: the controller output became
        non-finite at some tick (it was replaced by 0 there).
    """

    t: Array
    pos: Array
    vel: Array
    meas: Array
    ref: Array
    command: Array
    currents: Array
    gains: dict[str, Array]
    model_error: Array | None
    goal: Array
    t_end: Array
    i_max: float
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def batch(self) -> int:
        """Number of runs ``B``."""
        return self.pos.shape[1]

    def metrics(
        self, scene: Scene | None = None, *, window: float = 1.0, reach_tol: float = 50e-6
    ) -> Metrics:
        """:func:`magcarrier.control.metrics.evaluate` on this run (see there)."""
        return evaluate(
            self.t,
            self.ref,
            self.pos,
            self.goal,
            self.t_end,
            self.currents,
            self.i_max,
            scene=scene,
            window=window,
            reach_tol=reach_tol,
        )

    def take(self, runs: slice) -> SimResult:
        """The runs ``runs`` of the batch as a batch of their own.

        Parameters
        ----------
        runs : slice
            Runs to keep (along the batch axis ``B``).

        Returns
        -------
        SimResult
            Views of this result's arrays; ``t`` and ``i_max`` shared.
        """

        def cut(v: Array | None) -> Array | None:
            return None if v is None else v[:, runs]

        return replace(
            self,
            pos=cut(self.pos),
            vel=cut(self.vel),
            meas=cut(self.meas),
            ref=cut(self.ref),
            command=cut(self.command),
            currents=cut(self.currents),
            gains={k: cut(v) for k, v in self.gains.items()},
            model_error=cut(self.model_error),
            goal=self.goal[runs],
            t_end=self.t_end[runs],
            info={
                **self.info,
                **{
                    k: self.info[k][runs]
                    for k in ("diverged", "outcome", "stop_time", "stop_message")
                    if k in self.info
                },
            },
        )

    def run(self, j: int) -> SimResult:
        """Run ``j`` as a batch of one."""
        return self.take(slice(j, j + 1))


def _batch_size(controller: Controller, trajs: Sequence[Any], seeds: Any, *others: Any) -> int:
    sizes = {len(trajs)} if len(trajs) > 1 else set()
    if not isinstance(seeds, int | np.integer):
        sizes.add(len(seeds))
    for f in fields(controller):
        v = getattr(controller, f.name)
        if isinstance(v, np.ndarray | list | tuple) and np.ndim(v) >= 1:
            sizes.add(np.shape(v)[0])
    for o in others:
        if o is not None and np.ndim(o) >= 1:
            sizes.add(np.shape(o)[0])
    sizes.discard(1)
    if len(sizes) > 1:
        raise ParameterError("batch", sorted(sizes), "one batch size shared by every input")
    return sizes.pop() if sizes else 1


def _per_axis(controller: Controller) -> Controller:
    """Give (B,) gain arrays a trailing axis so they broadcast over the (B, 2) axes."""
    changes = {}
    for f in fields(controller):
        v = getattr(controller, f.name)
        if isinstance(v, np.ndarray | list | tuple) and np.ndim(v) == 1:
            changes[f.name] = np.asarray(v, dtype=float)[:, None]
    return replace(controller, **changes) if changes else controller


def simulate(
    trajectory: Trajectory | Sequence[Trajectory],
    controller: Controller,
    system: System,
    *,
    sampling: Sampling | None = None,
    disturbances: Disturbances | None = None,
    seed: int | Sequence[int] = 0,
    settle_time: float = 3.0,
    start: ArrayLike | None = None,
    limits: RunLimits | None = None,
) -> SimResult:
    """Simulate a batch of closed loops.

    Parameters
    ----------
    trajectory : Trajectory or sequence of B Trajectory
        Reference(s); each run starts at its reference's start.
    controller : PID, NPID or ANPID
        Per-axis controller; fields of shape (B,) are per-run gains, (B, 2) per run and axis.
    system : System
        Plant and allocation (:meth:`System.build`).
    sampling : Sampling, optional
        Camera rate, plant sub-steps, latency (default ``Sampling()``: 30 fps, 4, 1 frame).
    disturbances : Disturbances, optional
        Meniscus, noise, Brownian motion (default: none).
    seed : int or sequence of B int
        Random seeds (see the module docstring).
    settle_time : float
        Time simulated after the (longest) reference ends, s (>= 0).
    start : array_like, shape (2,) or (B, 2), optional
        Initial positions, m (default: the references' starts).
    limits : RunLimits, optional
        Work budget and stop rules (default ``RunLimits()``: 3600 s simulated, 2 GiB of
        logs; runs leaving the reservoir, turning non-finite or running away are
        stopped, see :mod:`magcarrier.control.run_limits`).

    Returns
    -------
    SimResult
        The logged batch.

    Raises
    ------
    ParameterError
        On inconsistent batch sizes or invalid settings, or a run over ``limits``'
        budget (before anything is allocated).

    Examples
    --------
    >>> import numpy as np
    >>> from magcarrier import PID, System, Trajectory, simulate
    >>> system = System.build("paper")
    >>> ref = Trajectory.from_path([[0.0, 0.0], [1e-3, 0.0]], speed=250e-6)
    >>> s, lim = system.output_scale, system.output_limit
    >>> pid = PID(kp=np.array([5.0, 25.0]) * s, u_min=-lim, u_max=lim)  # two runs
    >>> res = simulate(ref, pid, system, settle_time=1.0)
    >>> m = res.metrics()
    >>> res.batch, m.reached.tolist(), bool(m.sse[1] < m.sse[0])
    (2, [True, True], True)
    """
    from magcarrier.planning.trajectory import Trajectory

    sampling = sampling or Sampling()
    dist = disturbances or Disturbances()
    settle_time = require_positive("settle_time", settle_time, allow_zero=True)
    trajs = [trajectory] if isinstance(trajectory, Trajectory) else list(trajectory)
    require(
        len(trajs) >= 1 and all(isinstance(tr, Trajectory) for tr in trajs),
        "trajectory",
        type(trajectory).__name__,
        "a Trajectory or a non-empty sequence of Trajectory",
    )
    fs = getattr(system.plant, "force_scale", 1.0)
    st = None if start is None else np.asarray(start, dtype=float)
    bsz = _batch_size(controller, trajs, seed, fs, st if st is not None and st.ndim == 2 else None)
    if len(trajs) == 1:
        trajs = trajs * bsz
    seeds = [int(seed)] * bsz if isinstance(seed, int | np.integer) else [int(s) for s in seed]
    if len(seeds) == 1:
        seeds = seeds * bsz
    dt = sampling.dt
    h = dt / sampling.substeps
    ends = np.array([tr.t[-1] for tr in trajs], dtype=float)
    t_end = ends + settle_time
    n = int(np.floor(t_end.max() / dt + 1e-9)) + 1
    limits = limits or RunLimits()
    brownian = dist.stochastic and dist.diffusion(system.plant.drag) > 0
    check_budget(float(t_end.max()), n, bsz, sampling.substeps, brownian, limits)
    t = np.arange(n) * dt
    ref = np.stack([tr.at(t)[0] for tr in trajs], axis=1)  # (n, B, 2)
    goal = np.stack([tr.pos[-1] for tr in trajs])
    pos = ref[0].copy() if st is None else np.broadcast_to(st, (bsz, 2)).astype(float).copy()
    vel = np.zeros((bsz, 2))

    # random streams, one per run: measurement noise (n, 2), Brownian (n, substeps, 2)
    noise = np.zeros((n, bsz, 2))
    kicks = None
    diff = dist.diffusion(system.plant.drag)
    if dist.stochastic:
        if diff > 0:
            kicks = np.zeros((n, sampling.substeps, bsz, 2))
        for j, s in enumerate(seeds):
            rng_noise, rng_kick = (
                np.random.default_rng(c) for c in np.random.SeedSequence(s).spawn(2)
            )
            if dist.noise_std > 0:
                noise[:, j] = dist.noise_std * rng_noise.standard_normal((n, 2))
            if kicks is not None:
                kicks[:, :, j] = np.sqrt(2 * diff * h) * rng_kick.standard_normal(
                    (n, sampling.substeps, 2)
                )
    weight = apparent_weight(system.particle) if dist.meniscus is not None else 0.0

    ctrl = _per_axis(controller)
    state = ctrl.init_state((bsz, 2))
    is_anpid = isinstance(ctrl, ANPID)
    log_pos = np.empty((n, bsz, 2))
    log_vel = np.empty((n, bsz, 2))
    log_meas = np.empty((n, bsz, 2))
    log_cmd = np.empty((n, bsz, 2))
    log_cur = np.empty((n, bsz, 4))
    gain_names = ("kp", "ki", "kd", "kp_eff", "ki_eff", "kd_eff")
    log_gains = {k: np.empty((n, bsz, 2)) for k in gain_names}
    log_em = np.empty((n, bsz, 2)) if is_anpid else None
    frames = np.empty((n, bsz, 2))
    lat = sampling.latency_frames
    diverged = np.zeros(bsz, dtype=bool)
    # everything constant over the run is looked up or computed once, out of the loop
    plant = system.plant
    force = plant._force if isinstance(plant, FullPlant) else plant.force
    meniscus = dist.meniscus
    step = ExactStep(h, plant.mass, plant.drag)
    quantum = system.i_max / dist.current_levels if dist.current_levels else None
    log_kp, log_ki, log_kd = log_gains["kp"], log_gains["ki"], log_gains["kd"]
    log_kp_eff, log_ki_eff, log_kd_eff = (log_gains[g] for g in gain_names[3:])
    substeps = range(sampling.substeps)
    monitor = RunMonitor(bsz, dt, system.output_limit, limits, pos)
    for k in range(n):
        log_pos[k] = pos
        log_vel[k] = vel
        np.add(pos, noise[k], out=frames[k])
        y = frames[max(k - lat, 0)]
        log_kp[k], log_ki[k], log_kd[k] = state.kp, state.ki, state.kd
        state, u = ctrl.step(state, ref[k], y, dt)
        bad = ~np.isfinite(u)
        if bad.any():  # a diverging controller (e.g. runaway adaptation) commands nothing
            diverged |= bad.any(axis=-1)
            u = np.where(bad, 0.0, u)
        log_kp_eff[k], log_ki_eff[k], log_kd_eff[k] = state.kp_eff, state.ki_eff, state.kd_eff
        if log_em is not None:
            log_em[k] = state.model_error
        cur = allocate(
            u,
            y,
            system.actuation,
            system.model_particle,
            system.mode,
            system.i_max,
            b=system.b,
        )
        if quantum is not None:
            cur = np.round(cur / quantum) * quantum
        log_meas[k] = y
        log_cmd[k] = u
        log_cur[k] = cur
        for s in substeps:
            f = force(pos, cur)
            if meniscus is not None:
                f += meniscus.force(pos, weight)
            pos, vel = step(pos, vel, f)
            if kicks is not None:
                pos += kicks[k, s]
        if monitor.check(k, pos, vel, u, diverged):
            break
    monitor.fill([log_pos, log_vel, log_meas, log_cmd, log_cur, log_em, *log_gains.values()])
    return SimResult(
        t,
        log_pos,
        log_vel,
        log_meas,
        ref,
        log_cmd,
        log_cur,
        log_gains,
        log_em,
        goal,
        t_end,
        system.i_max,
        {
            "fps": sampling.fps,
            "substeps": sampling.substeps,
            "latency_frames": lat,
            "diverged": diverged,
            **monitor.info(),
        },
    )
