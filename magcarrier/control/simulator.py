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

Stages of :func:`simulate`: ``_prepare_batch`` (validate, size the batch, sample the
references at the ticks), ``_draw_random`` (the per-run random streams), ``_Logs``
(the logs, stored run by run), the tick loop in one of two *engines* — ``_loop_numpy``,
the numpy reference, or ``_loop_kernel``, the compiled kernel of
:mod:`magcarrier.control.kernel` (``engine=``; they agree to rounding, ≤ 1 nm), both
reading one ``_Loop`` — and the run monitor (:mod:`magcarrier.control.run_limits`) that
stops runs leaving the reservoir or running away. :func:`warm_up` compiles the kernel
(or loads it from numba's cache) before anything is timed.

Random numbers: run ``j`` draws its measurement noise and its Brownian steps from two
streams spawned from ``numpy.random.SeedSequence(seeds[j])``, tick by tick, so a batch
equals the same runs done one by one (also when the runs differ in length). An
``int`` seed gives every run the same stream (common random numbers: gain sets are
compared on the same noise). Deterministic for fixed seeds.
"""

from __future__ import annotations

import functools
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.control.allocation import I_MAX, allocate
from magcarrier.control.controllers import ANPID, Controller
from magcarrier.control.disturbances import Disturbances, Mismatch, Sampling, apparent_weight
from magcarrier.control.metrics import Metrics, evaluate, peak_reynolds
from magcarrier.control.plant import ExactStep, FullPlant, PaperPlant, Plant
from magcarrier.control.run_limits import RunLimits, RunMonitor, check_budget
from magcarrier.exceptions import StokesWarning
from magcarrier.validation import ParameterError, require, require_positive

if TYPE_CHECKING:  # pragma: no cover
    from magcarrier.physics.actuation import ActuationMap
    from magcarrier.physics.particle import Particle
    from magcarrier.planning.scene import Scene
    from magcarrier.planning.trajectory import Trajectory

__all__ = [
    "Engine",
    "SimResult",
    "System",
    "default_actuation",
    "kernel_supports",
    "physical_core_factor",
    "simulate",
    "warm_up",
]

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
        Sampling settings, ``particle_radius`` (the simulated particle's, m),
        ``reynolds_per_speed`` (its ``Re / |v|``, Eq 11, s/m) and ``diverged`` (B,) bool:
        the controller output became non-finite at some tick (it was replaced by 0 there).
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
        """:func:`magcarrier.control.metrics.evaluate` on this run (see there); collisions
        with the simulated particle's own radius (``info["particle_radius"]``: a true
        particle larger than the scene's touches a clot sooner), and its peak Reynolds
        number from its true speed (``info["reynolds_per_speed"]``)."""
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
            radius=self.info.get("particle_radius"),
            vel=self.vel,
            reynolds_per_speed=self.info.get("reynolds_per_speed"),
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


Engine = Literal["auto", "numpy", "numba"]
"""Simulator engines: the numpy reference, the compiled kernel, or the kernel where it applies."""


@dataclass(frozen=True, eq=False)
class _Batch:
    """Stage 1: the batch's time grid, references, goals, seeds and start states."""

    size: int
    seeds: list[int]
    t: Array
    ref: Array  # (n, B, 2)
    goal: Array  # (B, 2)
    t_end: Array  # (B,)
    start: Array  # (B, 2)

    @property
    def n(self) -> int:
        return self.t.size


def _prepare_batch(
    trajectory: Trajectory | Sequence[Trajectory],
    controller: Controller,
    system: System,
    seed: int | Sequence[int],
    settle_time: float,
    start: ArrayLike | None,
    sampling: Sampling,
    dist: Disturbances,
    limits: RunLimits,
) -> _Batch:
    """Validate the inputs, size the batch and sample the references at the ticks."""
    from magcarrier.planning.trajectory import Trajectory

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
    ends = np.array([tr.t[-1] for tr in trajs], dtype=float)
    t_end = ends + settle_time
    # the tick at t_end counts even when t_end/dt rounds to just below an integer
    n = int(np.floor(t_end.max() / dt + 1e-9)) + 1
    brownian = dist.stochastic and dist.diffusion(system.plant.drag) > 0
    # refused before any log or random array is allocated
    check_budget(float(t_end.max()), n, bsz, sampling.substeps, brownian, limits)
    t = np.arange(n) * dt
    sampled: dict[int, Array] = {}  # one evaluation per distinct trajectory object
    for tr in trajs:
        if id(tr) not in sampled:
            sampled[id(tr)] = tr.at(t)[0]
    ref = np.moveaxis(np.stack([sampled[id(tr)] for tr in trajs]), 0, 1)  # (n, B, 2), run-major
    goal = np.stack([tr.pos[-1] for tr in trajs])
    pos = ref[0].copy() if st is None else np.broadcast_to(st, (bsz, 2)).astype(float).copy()
    return _Batch(bsz, seeds, t, ref, goal, t_end, pos)


def _draw_random(
    batch: _Batch, dist: Disturbances, system: System, sampling: Sampling
) -> tuple[Array, Array | None]:
    """Stage 2: per-run streams, measurement noise (n, B, 2) and Brownian kicks
    (n, substeps, B, 2) or None (see the module docstring)."""
    n, bsz, sub = batch.n, batch.size, sampling.substeps
    kicks_rm = None
    diff = dist.diffusion(system.plant.drag)
    noisy = dist.stochastic and dist.noise_std > 0
    # run-major storage (see _run_major)
    noise_rm = np.empty((bsz, n, 2)) if noisy else np.zeros((bsz, n, 2))
    if dist.stochastic:
        h = sampling.dt / sub
        if diff > 0:
            kicks_rm = np.empty((bsz, n, sub, 2))
        # child i of SeedSequence(s).spawn(2) is SeedSequence(s, spawn_key=(i,)): build
        # only the streams in use, filling the logs in place (same numbers, less work)
        for j, s in enumerate(batch.seeds):
            if noisy:
                rng = np.random.Generator(
                    np.random.PCG64(np.random.SeedSequence(s, spawn_key=(0,)))
                )
                rng.standard_normal((n, 2), out=noise_rm[j])
            if kicks_rm is not None:
                rng = np.random.Generator(
                    np.random.PCG64(np.random.SeedSequence(s, spawn_key=(1,)))
                )
                rng.standard_normal((n, sub, 2), out=kicks_rm[j])
        if noisy:
            noise_rm *= dist.noise_std
        if kicks_rm is not None:
            kicks_rm *= np.sqrt(2 * diff * h)
    kicks = None if kicks_rm is None else np.moveaxis(kicks_rm, 0, 2)
    return np.moveaxis(noise_rm, 0, 1), kicks


_GAIN_NAMES = ("kp", "ki", "kd", "kp_eff", "ki_eff", "kd_eff")


def _run_major(n: int, bsz: int, *rest: int) -> Array:
    """An uninitialised ``(n, B, *rest)`` array stored run by run (a transposed view of a
    C-ordered ``(B, n, *rest)`` array): the compiled kernel writes each run's logs
    contiguously; numpy sees the usual ``(n, B, ...)`` axes."""
    store = np.empty((bsz, n, *rest))
    return np.moveaxis(store, 0, 1)


def _runs_first(a: Array) -> Array:
    """The C-ordered ``(B, n, ...)`` array behind a :func:`_run_major` view (no copy)."""
    out = np.moveaxis(a, 1, 0)
    require(bool(out.flags.c_contiguous), "log", out.shape, "a run-major log")
    return out


@dataclass(frozen=True, eq=False)
class _Logs:
    """Stage 3: the per-tick logs ``(n, B, ...)``, stored run-major, filled by an engine."""

    pos: Array
    vel: Array
    meas: Array
    cmd: Array
    cur: Array
    gains: dict[str, Array]
    model_error: Array | None
    gain_store: Array  # (6, B, n, 2), the gains' storage

    @classmethod
    def allocate(cls, n: int, bsz: int, anpid: bool) -> _Logs:
        store = np.empty((len(_GAIN_NAMES), bsz, n, 2))
        return cls(
            _run_major(n, bsz, 2),
            _run_major(n, bsz, 2),
            _run_major(n, bsz, 2),
            _run_major(n, bsz, 2),
            _run_major(n, bsz, 4),
            {k: np.moveaxis(store[i], 0, 1) for i, k in enumerate(_GAIN_NAMES)},
            _run_major(n, bsz, 2) if anpid else None,
            store,
        )

    def arrays(self) -> list[Array | None]:
        return [self.pos, self.vel, self.meas, self.cmd, self.cur, self.model_error,
                *self.gains.values()]  # fmt: skip


@dataclass(frozen=True, eq=False)
class _Loop:
    """What an engine of stage 4 reads: the batch, its random numbers and the settings."""

    batch: _Batch
    ctrl: Controller  # per axis (_per_axis)
    system: System
    sampling: Sampling
    dist: Disturbances
    noise: Array  # (n, B, 2), m
    kicks: Array | None  # (n, substeps, B, 2), m


def _loop_numpy(loop: _Loop, logs: _Logs, monitor: RunMonitor) -> NDArray[np.bool_]:
    """Stage 4 (reference engine): the tick loop in numpy, batch on the leading axis.
    Fills ``logs``; returns ``diverged`` (B,)."""
    batch, ctrl, system, sampling = loop.batch, loop.ctrl, loop.system, loop.sampling
    dist, noise, kicks = loop.dist, loop.noise, loop.kicks
    n, bsz = batch.n, batch.size
    dt = sampling.dt
    h = dt / sampling.substeps
    ref = batch.ref
    pos = batch.start.copy()
    vel = np.zeros((bsz, 2))
    weight = apparent_weight(system.particle) if dist.meniscus is not None else 0.0
    state = ctrl.init_state((bsz, 2))
    frames = np.empty((n, bsz, 2))
    lat = sampling.latency_frames
    diverged = np.zeros(bsz, dtype=bool)
    # everything constant over the run is looked up or computed once, out of the loop
    plant = system.plant
    force = plant._force if isinstance(plant, FullPlant) else plant.force
    meniscus = dist.meniscus
    step = ExactStep(h, plant.mass, plant.drag)
    quantum = system.i_max / dist.current_levels if dist.current_levels else None
    log_kp, log_ki, log_kd = (logs.gains[g] for g in _GAIN_NAMES[:3])
    log_kp_eff, log_ki_eff, log_kd_eff = (logs.gains[g] for g in _GAIN_NAMES[3:])
    log_em = logs.model_error
    substeps = range(sampling.substeps)
    for k in range(n):
        # camera: the state as the frame sees it (before this tick's plant steps); the
        # controller reads the frame taken lat ticks ago, the first one until then
        logs.pos[k] = pos
        logs.vel[k] = vel
        np.add(pos, noise[k], out=frames[k])
        y = frames[max(k - lat, 0)]
        # the linear gains this tick's output uses (A-NPID adapts them in step)
        log_kp[k], log_ki[k], log_kd[k] = state.kp, state.ki, state.kd
        state, u = ctrl.step(state, ref[k], y, dt)
        bad = ~np.isfinite(u)
        if bad.any():  # a diverging controller (e.g. runaway adaptation) commands nothing
            diverged |= bad.any(axis=-1)
            u = np.where(bad, 0.0, u)
        log_kp_eff[k], log_ki_eff[k], log_kd_eff[k] = state.kp_eff, state.ki_eff, state.kd_eff
        if log_em is not None:
            log_em[k] = state.model_error
        # the allocation knows only the measured position, not the true one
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
        logs.meas[k] = y
        logs.cmd[k] = u
        logs.cur[k] = cur
        # the currents are held over the frame; the force is evaluated at the true
        # position at each sub-step and held over it (exact step for a held force), and
        # Brownian motion adds the overdamped displacement sqrt(2Dh)·ξ (m/c ≪ h)
        for s in substeps:
            f = force(pos, cur)
            if meniscus is not None:
                f += meniscus.force(pos, weight)
            pos, vel = step(pos, vel, f)
            if kicks is not None:
                pos += kicks[k, s]
        if monitor.check(k, pos, vel, u, diverged):
            break
    return diverged


def kernel_supports(controller: Controller, system: System) -> bool:
    """Whether the compiled kernel (:mod:`magcarrier.control.kernel`) can run this loop.

    It covers :class:`PID`, :class:`NPID` and :class:`ANPID` with scalar
    ``tf, u_min, u_max, km, tm, plant_gain, gain_min, gain_max, alpha`` (gains of any
    batch shape), both plants and every allocation mode; a plant mass or drag given per
    run is left to the numpy engine.
    """
    from magcarrier.control.controllers import NPID, PID

    if type(controller) not in (PID, NPID, ANPID):
        return False
    names = ("tf", "u_min", "u_max", "km", "tm", "plant_gain", "gain_min", "gain_max", "alpha")
    if any(np.ndim(getattr(controller, a, 0.0)) != 0 for a in names):
        return False
    plant = system.plant
    return np.ndim(plant.mass) == 0 and np.ndim(plant.drag) == 0


def _map_geometry(act: ActuationMap | None) -> tuple[Array, Array]:
    """Cell coefficients and ``(half_width, cells per m, n cells)`` of a map (dummies for None)."""
    if act is None:  # read-only like a map's coefficients: one compiled signature
        dummy = np.zeros((1, 1, 4, 4, 24))
        dummy.setflags(write=False)
        return dummy, np.array([1.0, 1.0, 1.0])
    ncell = act.grid.size - 1
    return act.coeffs, np.array([act.half_width, ncell / (2.0 * act.half_width), float(ncell)])


def _loop_kernel(loop: _Loop, logs: _Logs, monitor: RunMonitor) -> NDArray[np.bool_]:
    """Stage 4 (compiled engine): pack the loop for :func:`magcarrier.control.kernel.run_batch`,
    run it, and replay its stops into ``monitor``. Fills ``logs``; returns ``diverged``."""
    from magcarrier.control import kernel
    from magcarrier.control.controllers import NPID
    from magcarrier.control.plant import _step_coefficients

    batch, ctrl, system, sampling = loop.batch, loop.ctrl, loop.system, loop.sampling
    dist = loop.dist
    bsz, dt = batch.size, sampling.dt
    shape = (bsz, 2)

    def per_run(v: ArrayLike) -> Array:
        return np.broadcast_to(np.asarray(v, dtype=float), shape)

    is_anpid = isinstance(ctrl, ANPID)
    kind = (
        kernel.CTRL_ANPID
        if is_anpid
        else (kernel.CTRL_NPID if isinstance(ctrl, NPID) else kernel.CTRL_PID)
    )
    zero = 0.0  # a PID has no τ terms and an NPID no adaptation: their rows are 0
    names = ("kp", "ki", "kd", "w1", "w2", "w3", "v1", "v2", "v3", "gamma1", "gamma2", "gamma3")
    g = np.ascontiguousarray(np.stack([per_run(getattr(ctrl, a, zero)) for a in names]))
    cs = np.array(
        [
            float(ctrl.tf),
            float(ctrl.u_min),
            float(ctrl.u_max),
            1.0 if ctrl.derivative_on == "measurement" else 0.0,
            float(getattr(ctrl, "km", 1.0)),
            float(getattr(ctrl, "tm", 1.0)),
            float(getattr(ctrl, "plant_gain", 1.0)),
            float(getattr(ctrl, "gain_min", 0.0)),
            float(getattr(ctrl, "gain_max", np.inf)),
            1.0 if getattr(ctrl, "adaptation", "mit") == "normalized" else 0.0,
            float(getattr(ctrl, "alpha", 1.0)),
        ]
    )
    model_a = system.model_particle.magnetic_coefficient
    if system.mode == "paper":
        alloc, ab = kernel.ALLOC_PAPER, 0.0
    elif system.actuation is None:
        b = system.b
        if b is None:
            from magcarrier.paper import b_constant

            b = b_constant("paper")
        alloc, ab = kernel.ALLOC_FORCE_CONST, model_a * require_positive("b", b)
    else:
        alloc, ab = kernel.ALLOC_FORCE_MAP, 0.0
    model_coeffs, model_geom = _map_geometry(
        system.actuation if alloc == kernel.ALLOC_FORCE_MAP else None
    )
    plant = system.plant
    if isinstance(plant, FullPlant):
        plant_kind = kernel.PLANT_FULL
        plant_coeffs, plant_geom = _map_geometry(plant.actuation)
        gain = np.broadcast_to(np.asarray(plant._gain, dtype=float)[..., 0], (bsz,))
    else:
        plant_kind = kernel.PLANT_PAPER
        plant_coeffs, plant_geom = _map_geometry(None)
        scale = np.asarray(plant.force_scale, dtype=float)
        gain = np.broadcast_to(scale * plant.magnetic_coefficient * plant.b, (bsz,))
    men = dist.meniscus
    men_arr = np.zeros(6)
    if men is not None:
        weight = apparent_weight(system.particle)
        men_arr[:] = [
            1.0,
            men.capillary_length,
            men.half_width,
            men.wall_height,
            men.strength,
            weight,
        ]
    h = dt / sampling.substeps
    c, lag, decay = (
        float(np.asarray(x).ravel()[0]) for x in _step_coefficients(h, plant.mass, plant.drag)
    )
    lim = monitor.limits
    quantum = system.i_max / dist.current_levels if dist.current_levels else 0.0
    kicks = loop.kicks
    args = kernel.KernelArgs(
        n=batch.n,
        substeps=sampling.substeps,
        latency=sampling.latency_frames,
        dt=dt,
        ref=_runs_first(batch.ref),
        start=np.ascontiguousarray(batch.start),
        noise=_runs_first(loop.noise),
        kicks=np.moveaxis(kicks, 2, 0) if kicks is not None else np.zeros((1, 1, 1, 2)),
        has_kicks=kicks is not None,
        ctrl_kind=kind,
        gains=g,
        ctrl_scalars=cs,
        alloc_kind=alloc,
        model_coeffs=model_coeffs,
        model_geom=model_geom,
        model_a=float(model_a),
        ab_const=float(ab),
        i_max=float(system.i_max),
        quantum=float(quantum),
        newton_iterations=8,  # allocation._refine's default
        plant_kind=plant_kind,
        plant_coeffs=plant_coeffs,
        plant_geom=plant_geom,
        plant_gain=np.array(gain, dtype=float),  # a writeable copy: one compiled signature
        meniscus=men_arr,
        step=np.array([c, lag, decay, h]),
        monitor=np.array([lim.half_width, monitor.max_output]),
        log_pos=_runs_first(logs.pos),
        log_vel=_runs_first(logs.vel),
        log_meas=_runs_first(logs.meas),
        log_cmd=_runs_first(logs.cmd),
        log_cur=_runs_first(logs.cur),
        log_gains=logs.gain_store,
        log_em=_runs_first(logs.model_error)
        if logs.model_error is not None
        else np.zeros((1, 1, 2)),
    )
    return _replay_stops(kernel.run_batch(args), batch.n, monitor)


def _replay_stops(stops: NDArray[np.int64], n: int, monitor: RunMonitor) -> NDArray[np.bool_]:
    """Give ``monitor`` the kernel's per-run stops as the numpy loop would have.

    The numpy loop ends when every run has stopped (tick ``K``), so the ticks after
    ``K`` are not simulated and a controller diverging after ``K`` is not seen:
    ``diverged`` counts only first divergences at or before the last simulated tick.
    """
    tick, code, div = stops[:, 0], stops[:, 1], stops[:, 2]
    bsz = tick.size
    for k in np.unique(tick[tick >= 0]):
        at = tick == k
        pos = np.zeros((bsz, 2))
        pos[at & (code == 1)] = np.nan
        pos[at & (code == 2)] = 2.0 * monitor.limits.half_width
        monitor.check(int(k), pos, np.zeros((bsz, 2)), np.zeros((bsz, 2)), at & (code == 3))
    last = int(tick.max()) if bool(np.all(tick >= 0)) else n - 1
    monitor.ticks = last + 1
    return (div >= 0) & (div <= last)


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
    engine: Engine = "auto",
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
    engine : {"auto", "numpy", "numba"}
        ``"numpy"``: the reference loop in numpy; ``"numba"``: the compiled kernel
        (:mod:`magcarrier.control.kernel`, agrees with numpy to rounding, ≤ 1 nm);
        ``"auto"``: the kernel where :func:`kernel_supports` the loop, else numpy.

    Returns
    -------
    SimResult
        The logged batch (``info["engine"]`` says which engine ran).

    Warns
    -----
    StokesWarning
        When the particle's Reynolds number (Eq 11, from its true speed) passes
        :data:`magcarrier.physics.particle.STOKES_RE_MAX` in some run: the Stokes drag the
        plant rests on does not hold there.

    Raises
    ------
    ParameterError
        On inconsistent batch sizes or invalid settings, an engine that cannot run the
        loop, or a run over ``limits``' budget (before anything is allocated).

    Examples
    --------
    >>> import numpy as np
    >>> from magcarrier import PID, System, Trajectory, simulate
    >>> system = System.build("paper")
    >>> ref = Trajectory.from_path([[0.0, 0.0], [1e-3, 0.0]], speed=250e-6)
    >>> s, lim = system.output_scale, system.output_limit
    >>> pid = PID(kp=np.array([5.0, 25.0]) * s, u_min=-lim, u_max=lim)  # two runs
    >>> res = simulate(ref, pid, system, settle_time=1.0, engine="numpy")
    >>> m = res.metrics()
    >>> res.batch, m.reached.tolist(), bool(m.sse[1] < m.sse[0])
    (2, [True, True], True)
    """
    sampling = sampling or Sampling()
    dist = disturbances or Disturbances()
    limits = limits or RunLimits()
    require(engine in ("auto", "numpy", "numba"), "engine", engine, "'auto', 'numpy' or 'numba'")
    batch = _prepare_batch(
        trajectory, controller, system, seed, settle_time, start, sampling, dist, limits
    )
    noise, kicks = _draw_random(batch, dist, system, sampling)
    # x and y are two more batch entries of one per-axis controller: state (B, 2)
    ctrl = _per_axis(controller)
    is_anpid = isinstance(ctrl, ANPID)
    logs = _Logs.allocate(batch.n, batch.size, is_anpid)
    monitor = RunMonitor(batch.size, sampling.dt, system.output_limit, limits, batch.start)
    supported = kernel_supports(controller, system)
    if engine == "numba" and not supported:
        raise ParameterError(
            "engine", engine, "'numpy' or 'auto' for this loop (see kernel_supports)"
        )
    use_kernel = engine == "numba" or (engine == "auto" and supported)
    run_loop = _loop_kernel if use_kernel else _loop_numpy
    loop = _Loop(batch, ctrl, system, sampling, dist, noise, kicks)
    diverged = run_loop(loop, logs, monitor)
    # the ticks after every run stopped were not simulated: they repeat the last one
    monitor.fill(logs.arrays())
    re_per_speed = float(system.particle.reynolds(1.0))
    _warn_outside_stokes(batch, logs.vel, re_per_speed)
    return SimResult(
        batch.t,
        logs.pos,
        logs.vel,
        logs.meas,
        batch.ref,
        logs.cmd,
        logs.cur,
        logs.gains,
        logs.model_error,
        batch.goal,
        batch.t_end,
        system.i_max,
        {
            "fps": sampling.fps,
            "substeps": sampling.substeps,
            "latency_frames": sampling.latency_frames,
            "diverged": diverged,
            "engine": "numba" if use_kernel else "numpy",
            "particle_radius": float(system.particle.radius),
            "reynolds_per_speed": re_per_speed,
            **monitor.info(),
        },
    )


def _warn_outside_stokes(batch: _Batch, vel: Array, re_per_speed: float) -> None:
    """Warn (:class:`StokesWarning`) when some run's peak Reynolds number passes
    :data:`magcarrier.physics.particle.STOKES_RE_MAX`.

    The text is the same for every batch, so Python's default filter says it once per
    calling line however many batches pass the bound; the numbers are each run's
    ``Metrics.reynolds``.
    """
    from magcarrier.physics.particle import STOKES_RE_MAX

    if np.any(peak_reynolds(batch.t, vel, batch.t_end, re_per_speed) > STOKES_RE_MAX):
        warnings.warn(
            StokesWarning(
                "a run left the range of Stokes drag: the particle's Reynolds number (Eq 11) "
                f"passed {STOKES_RE_MAX:g}, where Oseen's inertial correction (3 Re/16) is "
                "already 19 %; that run rests on a drag model outside its range (its peak is "
                "Metrics.reynolds, reynolds_max in summaries and run tables)"
            ),
            stacklevel=3,
        )


def warm_up() -> float:
    """Compile the simulator's kernel (:mod:`magcarrier.control.kernel`), or load it from
    numba's cache, with a one-run batch; return the wall seconds that took.

    The imports are done before the clock starts, so the time is that of compiling or
    loading the machine code (and the tiny run).
    """
    from magcarrier.control import kernel  # noqa: F401  (imports numba before the clock)
    from magcarrier.control.controllers import PID
    from magcarrier.planning.trajectory import Trajectory

    t0 = time.perf_counter()
    tr = Trajectory.from_path(np.array([[0.0, 0.0], [1e-4, 0.0]]), speed=1e-3)
    simulate(tr, PID(), System.build("paper"), settle_time=0.0, engine="numba")
    return time.perf_counter() - t0
