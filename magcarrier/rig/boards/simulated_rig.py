"""The simulated rig: simulated plant, simulated camera, and a board speaking the real protocol.

``magcarrier rig run --sim`` runs the unchanged host loop
(:class:`magcarrier.rig.run.loop.ControlLoop`, the real
:class:`magcarrier.rig.link.link.FirmwareLink` over a pseudo-terminal) against

* a **board**: the real firmware ``.elf`` running in the AVR simulator
  (:class:`magcarrier.rig.boards.simboard.SimBoard`) when simavr and the built
  firmware are available, otherwise the pure-Python stand-in
  (:class:`magcarrier.rig.boards.standin.StandInBoard`) that speaks the same
  protocol. :func:`open_board` chooses; the run's metadata says which ran
  (``board.kind``). With ``CI=true`` in the environment the stand-in is refused
  (CI must exercise the real firmware);
* a **plant**: :class:`SimPlant`, the particle under the four coils
  (:class:`magcarrier.control.simulator.System`: the full actuation-map force or the
  paper's linear model, the wall meniscus, Brownian motion), integrated with
  :func:`magcarrier.control.plant.exact_step` on sub-steps of the frame period. The
  coil currents are what the *board applies*: the duties read back from the
  board (the firmware's outputs, after its clamp and its watchdog), turned
  into currents by the coil calibration. A cut link therefore leaves the
  plant under the firmware's watchdog, as on the real rig;
* a **camera**: :class:`magcarrier.rig.run.cameras.SimulatedCamera` rendering the
  plant's true position with :class:`magcarrier.vision.render.Renderer`.

*Rig-like by default.* The simulated rig stands for the physical one, so by
default it has the lab's imperfections, each switchable and recorded in the
run's ``meta.json`` (``simulation``): coils with the physically consistent core
factor (:func:`magcarrier.control.simulator.physical_core_factor`, ≈ 5.7 instead of the
paper's bare μr = 100, which stays selectable) on the spec's supply
(``rig/protocol/protocol.toml``: 15 V), the wall meniscus, Brownian motion, a
true plant that differs from the controller's model (:data:`RIG_MISMATCH`),
one frame of camera latency, and the real detector on rendered frames.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.exceptions import BoardUnavailable
from magcarrier.rig.link.coil_calibration import CoilCalibration
from magcarrier.validation import (
    ParameterError,
    require,
    require_in_range,
    require_int,
    require_positive,
)
from magcarrier.vision.pixel_calibration import require_point

__all__ = [
    "RIG_MISMATCH",
    "Board",
    "BoardUnavailable",
    "CoilGainPlant",
    "SimPlant",
    "SimRig",
    "SimRigOptions",
    "SimavrBoard",
    "make_renderer",
    "open_board",
    "sim_coils",
    "simavr_available",
]


class Board(Protocol):
    """A simulated board: a serial port and the outputs it applies."""

    kind: str
    port: str

    def applied_duties(self) -> NDArray[np.float64]:
        """Duties the board drives right now, (4,) in [0, 1]."""
        ...

    def close(self) -> None:
        """Stop the board."""
        ...


class SimPlant:
    """The particle under the coils, advanced frame by frame with what the board applies.

    Parameters
    ----------
    system : magcarrier.control.simulator.System
        True plant (``system.plant.force(xy, currents)``, ``mass``, ``drag``) and
        particle (for the meniscus' apparent weight).
    start : array_like, shape (2,)
        Initial position, m.
    duties : callable
        ``duties() -> (4,)``: the board's applied duties, read at each frame.
    coils : CoilCalibration
        Duties → currents.
    disturbances : magcarrier.control.disturbances.Disturbances, optional
        Meniscus and Brownian motion (``noise_std`` is not used here: the
        measurement noise comes from the rendered frames and the detector).
    substeps : int
        Plant steps per :meth:`advance` call.
    seed : int
        Seed of the Brownian motion.
    half_width : float
        Half the reservoir's side, m: the particle's centre stays a radius
        inside the walls (it stops there, velocity zeroed), so a runaway
        command cannot send it out of the model's domain.
    drift : callable, optional
        ``drift(xy (2,) m) -> (2,) m/s``: a background flow; it adds the force
        ``drag · drift(xy)`` (the particle moves with the flow).
    """

    def __init__(
        self,
        system: Any,
        start: ArrayLike,
        duties: Callable[[], ArrayLike],
        coils: CoilCalibration,
        *,
        disturbances: Any = None,
        substeps: int = 4,
        seed: int = 0,
        half_width: float = 5e-3,
        drift: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
    ) -> None:
        from magcarrier.control.disturbances import Disturbances, apparent_weight

        p = require_point("start", start, "m")
        self.system = system
        self.coils = coils
        self.duties = duties
        self.substeps = require_int("substeps", substeps, minimum=1, maximum=10_000)
        self.disturbances = disturbances if disturbances is not None else Disturbances()
        self._weight = (
            apparent_weight(system.particle) if self.disturbances.meniscus is not None else 0.0
        )
        self._diffusion = self.disturbances.diffusion(system.plant.drag)
        self._rng = np.random.default_rng(seed)
        self._limit = float(half_width) - float(system.particle.radius)
        require(self._limit > 0, "half_width", half_width, "> the particle radius")
        self.drift = drift
        self._pos = p.copy()
        self._vel = np.zeros(2)
        self.t = 0.0
        self.last_currents = np.zeros(4)

    @property
    def position(self) -> NDArray[np.float64]:
        """True position, (2,) m."""
        return self._pos.copy()

    @property
    def velocity(self) -> NDArray[np.float64]:
        """True velocity, (2,) m/s."""
        return self._vel.copy()

    def advance(self, dt: float) -> None:
        """Integrate over ``dt`` s with the currents of the board's present duties."""
        from magcarrier.control.plant import exact_step

        if not (np.isfinite(dt) and dt > 0):
            raise ParameterError("dt", dt, "> 0 (s)")
        cur = self.coils.currents(np.clip(np.asarray(self.duties(), dtype=float), 0.0, 1.0))
        self.last_currents = cur
        h = dt / self.substeps
        plant = self.system.plant
        men = self.disturbances.meniscus
        for _ in range(self.substeps):
            f = plant.force(self._pos, cur)
            if men is not None:
                f = f + men.force(self._pos, self._weight)
            if self.drift is not None:
                f = f + plant.drag * np.asarray(self.drift(self._pos), dtype=float)
            self._pos, self._vel = exact_step(self._pos, self._vel, f, h, plant.mass, plant.drag)
            if self._diffusion > 0:
                kick = np.sqrt(2 * self._diffusion * h) * self._rng.standard_normal(2)
                self._pos = self._pos + kick
            wall = np.abs(self._pos) > self._limit
            if np.any(wall):  # at the reservoir wall: stopped there
                self._pos = np.clip(self._pos, -self._limit, self._limit)
                self._vel = np.where(wall, 0.0, self._vel)
        self.t += dt


def make_renderer(
    config: Any = None, seed: int = 0
) -> Callable[[NDArray[np.float64] | None, int], NDArray[np.uint8]]:
    """A ``renderer(position or None, frame index) -> BGR image`` for the simulated camera.

    Parameters
    ----------
    config : magcarrier.vision.render.RenderConfig, optional
        Appearance and camera calibration (default ``RenderConfig()``).
    seed : int
        Seed of the static scene and the sensor noise.
    """
    from magcarrier.vision.render import Renderer

    renderer = Renderer(config, seed)

    def render(position: NDArray[np.float64] | None, index: int) -> NDArray[np.uint8]:
        return renderer.render(position, int(index))[0]

    render.config = renderer.config  # type: ignore[attr-defined]
    return render


BoardKind = Literal["auto", "simavr", "standin"]


def open_board(kind: BoardKind = "auto", **kwargs: Any) -> Board:
    """Start a simulated board speaking the rig protocol on a pseudo-terminal.

    Parameters
    ----------
    kind : {"auto", "simavr", "standin"}
        ``"simavr"``: the real firmware in the AVR simulator; ``"standin"``: the
        pure-Python stand-in; ``"auto"``: simavr when available, else the
        stand-in, except under ``CI=true`` where simavr is required.
    **kwargs
        Passed to the board's constructor.

    Returns
    -------
    Board
        Its ``kind`` is ``"simavr"`` or ``"standin"``.

    Raises
    ------
    BoardUnavailable
        When the requested board cannot run here.
    """
    if kind not in ("auto", "simavr", "standin"):
        raise ParameterError("board", kind, "'auto', 'simavr' or 'standin'")
    in_ci = os.environ.get("CI", "").lower() in ("1", "true", "yes")
    if kind in ("auto", "simavr"):
        if simavr_available():
            return SimavrBoard(**kwargs)
        if kind == "simavr" or in_ci:
            raise BoardUnavailable(
                "the AVR simulator or the firmware is not available: install simavr "
                "(make apt-deps) and build with make firmware harness"
            )
    from magcarrier.rig.boards.standin import StandInBoard

    return StandInBoard(**kwargs)


class SimavrBoard:
    """The real firmware in the AVR simulator (:class:`magcarrier.rig.boards.simboard.SimBoard`).

    Parameters
    ----------
    **kwargs
        Passed to ``SimBoard`` (``speed``, ``build`` …).

    Attributes
    ----------
    kind : str
        ``"simavr"``.
    port : str
        The harness' pseudo-terminal.
    """

    kind = "simavr"

    def __init__(self, **kwargs: Any) -> None:
        from magcarrier.rig.boards.simboard import SimBoard, SimBoardError

        try:
            self.board = SimBoard(**kwargs).start()
        except SimBoardError as err:
            raise BoardUnavailable(str(err)) from None
        self.port = self.board.port

    def applied_duties(self) -> NDArray[np.float64]:
        """Duties on the simulated enable pins (the firmware's 8-bit PWM), (4,)."""
        return self.board.pins().duties

    def pins(self) -> Any:
        """Latest :class:`~magcarrier.rig.boards.simboard.PinState`."""
        return self.board.pins()

    def info(self) -> dict[str, Any]:
        """Description for a dataset's metadata."""
        return {
            "kind": self.kind,
            "port": self.port,
            "firmware": str(self.board.firmware),
            "harness": str(self.board.harness),
        }

    def close(self) -> None:
        """Stop the harness."""
        self.board.close()


def simavr_available() -> bool:
    """Whether the AVR simulator and the firmware can run here: built, or buildable from the
    source checkout's ``rig/simavr`` (an installed wheel has neither: ``"auto"`` then opens
    the stand-in)."""
    from magcarrier.rig.boards.simboard import FIRMWARE, HARNESS, ROOT, SimBoard

    built = HARNESS.exists() and FIRMWARE.exists()
    buildable = (ROOT / "rig" / "simavr" / "Makefile").is_file()
    return SimBoard.available() and (built or buildable)


def sim_coils() -> CoilCalibration:
    """The simulated rig's coil calibration: the spec's coils and supply (:meth:`CoilCalibration.from_spec`).

    With the physically consistent core factor the particle moves at about
    3.9 mm/s per A² at the centre, so the paper's speeds take 0.1-0.2 A; one
    step of the firmware's 8-bit PWM on the 15 V supply (≈ 9.5 mA) changes
    that speed by a few µm/s only. A real rig sets its own supply in
    ``rig/protocol/protocol.toml``.
    """
    return CoilCalibration.from_spec()


def _rig_mismatch() -> Any:
    from magcarrier.control.disturbances import Mismatch

    return Mismatch(core_factor=-0.1, susceptibility=-0.1)


RIG_MISMATCH = _rig_mismatch()
"""Default model mismatch of the simulated rig: the true core factor and χm are
each 10 % below the controller's model, so the true coil force is 26 % weaker
(``0.9²`` from the field, about ``0.9`` from χm): the core-factor estimate rests
on a demagnetisation model of the rod (:class:`magcarrier.physics.iron_core.CoreModel`), and
χm of a commercial particle is known to tens of percent."""


@dataclass(frozen=True)
class SimRigOptions:
    """Settings of a simulated rig (frozen, validated; every one recorded in ``meta.json``).

    Parameters
    ----------
    board : {"auto", "simavr", "standin"}
        Which board runs the protocol (see :func:`open_board`).
    fps : float
        Camera frame rate, frames/s, in (0, 1000].
    realtime : bool
        Pace the camera in wall time (like the real rig) or run lockstep.
    seed : int
        Seed of the rendered scene, the sensor noise and the Brownian motion, >= 0.
    model : {"full", "paper"}
        Plant model level (:meth:`magcarrier.control.simulator.System.build`).
    mode : {"paper", "force"}
        Allocation mode (controller output = current or force).
    meniscus : bool
        Wall meniscus force on (:class:`magcarrier.control.disturbances.Meniscus`).
    brownian : bool
        Brownian motion on.
    core_factor : float, optional
        Coil core factor of the model and (before the mismatch) of the truth;
        default :func:`magcarrier.control.simulator.physical_core_factor` (≈ 5.7), the
        paper's bare μr is ``magcarrier.physics.coil.Coil().core_factor`` (100).
    mismatch : magcarrier.control.disturbances.Mismatch or None
        How the true plant differs from the controller's model (default
        :data:`RIG_MISMATCH`; ``None``: none). Ignored when ``truth`` is given.
    latency_frames : int
        Camera latency, frames, 0-10 (default 1). Replaced by ``truth``'s.
    truth : magcarrier.rig.calibration.plant_calibration.PlantCalibration, optional
        The true plant as a calibration (``rig run --sim --truth FILE``): per-coil
        effective core factors (with the model particle), latency and drift field;
        replaces ``mismatch`` and ``latency_frames``.
    start : array_like, shape (2,), optional
        Initial true position, m.
    drop, hide : callable, optional
        Camera faults (see :class:`~magcarrier.rig.run.cameras.SimulatedCamera`).
    duration_s : float, optional
        Camera stream length, s.
    coils : CoilCalibration, optional
        Default :func:`sim_coils`.
    render_config : magcarrier.vision.render.RenderConfig, optional
        Appearance and camera calibration of the frames.
    link_timeout_s : float
        Reply timeout of the serial link per attempt, s (0.1 s, twice the
        link's default: the AVR simulator, paced to wall time, stalls for tens
        of ms on a loaded machine; the firmware's 200 ms watchdog still bounds
        how long the coils stay on without the host).
    watchdog_timeout_s : float, optional
        Host-silence watchdog of the firmware, s, in [0.01, 5] (None: the firmware's
        default, 200 ms). The watchdog runs in wall time; a *lockstep* run on a heavily
        loaded machine can stall longer than 200 ms between two commands, which trips it
        and switches the coils off for a frame the simulated physics never waited for:
        lockstep studies that must not depend on machine load set it longer (with a
        longer ``link_timeout_s``).
    """

    board: BoardKind = "auto"
    fps: float = 30.0
    realtime: bool = False
    seed: int = 0
    model: Literal["full", "paper"] = "full"
    mode: Literal["paper", "force"] = "paper"
    meniscus: bool = True
    brownian: bool = True
    core_factor: float | None = None
    mismatch: Any = RIG_MISMATCH
    latency_frames: int = 1
    truth: Any = None
    start: tuple[float, float] | None = None
    drop: Callable[[int], bool] | None = None
    hide: Callable[[int], bool] | None = None
    duration_s: float | None = None
    coils: CoilCalibration | None = None
    render_config: Any = None
    link_timeout_s: float = 0.1
    watchdog_timeout_s: float | None = None

    def __post_init__(self) -> None:
        require(self.board in ("auto", "simavr", "standin"), "board", self.board,
                "'auto', 'simavr' or 'standin'")  # fmt: skip
        require_in_range("fps", self.fps, 0.0, 1000.0, lo_open=True)
        require_int("seed", self.seed, minimum=0)
        require(self.model in ("full", "paper"), "model", self.model, "'full' or 'paper'")
        require(self.mode in ("paper", "force"), "mode", self.mode, "'paper' or 'force'")
        if self.core_factor is not None:
            require_positive("core_factor", self.core_factor)
        require_int("latency_frames", self.latency_frames, minimum=0, maximum=10)
        if self.truth is not None:
            require(hasattr(self.truth, "gains"), "truth", self.truth, "a PlantCalibration")
        if self.start is not None:
            object.__setattr__(self, "start", tuple(require_point("start", self.start, "m")))
        if self.duration_s is not None:
            require_positive("duration_s", self.duration_s)
        require_positive("link_timeout_s", self.link_timeout_s)
        if self.watchdog_timeout_s is not None:
            require_in_range("watchdog_timeout_s", self.watchdog_timeout_s, 0.01, 5.0)

    @property
    def true_latency_frames(self) -> int:
        """The camera's latency: ``truth``'s when given, else :attr:`latency_frames`."""
        return self.truth.latency_frames if self.truth is not None else self.latency_frames


class CoilGainPlant:
    """A plant whose coil ``k`` field is ``gains[k]`` times the base plant's.

    The force of currents ``I`` is the base force of ``gains · I`` (the field is linear
    in the current, the force quadratic in the field), cross terms included.

    Parameters
    ----------
    base : magcarrier.control.plant.FullPlant or PaperPlant
        The model plant (``force``, ``mass``, ``drag``).
    gains : array_like, shape (4,)
        Per-coil field gains, > 0.
    """

    def __init__(self, base: Any, gains: ArrayLike) -> None:
        g = np.asarray(gains, dtype=float).reshape(-1)
        require(g.size == 4 and bool(np.all(np.isfinite(g) & (g > 0))), "gains", gains,
                "4 numbers > 0")  # fmt: skip
        self.base = base
        self.gains = g

    @property
    def mass(self) -> float:
        """Particle mass, kg."""
        return self.base.mass

    @property
    def drag(self) -> float:
        """Stokes drag, N·s/m."""
        return self.base.drag

    def force(self, xy: ArrayLike, currents: ArrayLike) -> NDArray[np.float64]:
        """Force at ``xy`` (..., 2) m of ``currents`` (..., 4) A, N, shape (..., 2)."""
        return self.base.force(xy, np.asarray(currents, dtype=float) * self.gains)


class SimRig:
    """Board, link, plant and camera of one simulated-rig run (a context manager).

    Parameters
    ----------
    trajectory : magcarrier.planning.trajectory.Trajectory
        Reference; the particle starts at its start unless ``options.start`` is given.
    options : SimRigOptions, optional
        The rig's settings (default ``SimRigOptions()``: rig-like).
    **changes
        Fields of :class:`SimRigOptions` to change (``SimRig(traj, seed=3)``).
    """

    def __init__(
        self, trajectory: Any, options: SimRigOptions | None = None, **changes: Any
    ) -> None:
        from magcarrier.control.disturbances import Disturbances, Meniscus
        from magcarrier.control.simulator import System, physical_core_factor
        from magcarrier.rig.link.link import FirmwareLink
        from magcarrier.rig.run.cameras import SimulatedCamera
        from magcarrier.vision.render import RenderConfig

        opts = options if options is not None else SimRigOptions()
        if changes:
            unknown = set(changes) - {f.name for f in fields(SimRigOptions)}
            if unknown:
                raise ParameterError("SimRig", sorted(unknown), "fields of SimRigOptions")
            opts = replace(opts, **changes)
        self.options = opts
        cf = physical_core_factor() if opts.core_factor is None else float(opts.core_factor)
        truth = opts.truth
        mismatch = None if truth is not None else opts.mismatch
        latency = opts.true_latency_frames
        self.settings = {
            "fps": opts.fps,
            "realtime": opts.realtime,
            "seed": opts.seed,
            "model": opts.model,
            "mode": opts.mode,
            "meniscus": opts.meniscus,
            "brownian": opts.brownian,
            "core_factor": cf,
            "mismatch": None if mismatch is None else asdict(mismatch),
            "latency_frames": latency,
            "truth": None if truth is None else truth.to_dict(),
            "watchdog_timeout_s": opts.watchdog_timeout_s,
            "detector": "magcarrier.vision.detect on rendered frames",
        }
        self.mode = opts.mode
        self.coils = opts.coils if opts.coils is not None else sim_coils()
        self.system = System.build(opts.model, opts.mode, core_factor=cf, mismatch=mismatch)
        drift = None
        if truth is not None:
            gains = np.asarray(truth.core_factors) / cf
            self.system = replace(self.system, plant=CoilGainPlant(self.system.plant, gains))
            drift = truth.drift if truth.has_drift else None
        self.render_config = (
            opts.render_config if opts.render_config is not None else RenderConfig()
        )
        self.calibration = self.render_config.calibration
        self.board: Any = open_board(opts.board)
        self.link: Any = None
        self.camera: Any = None
        try:
            self.link = FirmwareLink.open(self.board.port, timeout=opts.link_timeout_s)
            if opts.watchdog_timeout_s is not None:
                self.link.config(watchdog_timeout_s=opts.watchdog_timeout_s)
            self.status = self.link.status()
            self.disturbances = Disturbances(
                meniscus=Meniscus() if opts.meniscus else None, brownian=opts.brownian
            )
            start_xy = trajectory.pos[0] if opts.start is None else opts.start
            self.plant = SimPlant(
                self.system,
                start_xy,
                self.board.applied_duties,
                self.coils,
                disturbances=self.disturbances,
                seed=opts.seed,
                drift=drift,
            )
            self.renderer = make_renderer(self.render_config, opts.seed)
            self.camera = SimulatedCamera(
                self.plant,
                self.renderer,
                fps=opts.fps,
                realtime=opts.realtime,
                drop=opts.drop,
                hide=opts.hide,
                duration_s=opts.duration_s,
                latency_frames=latency,
            )
        except BaseException:
            self.close()
            raise

    @property
    def kind(self) -> str:
        """Which board ran: ``"simavr"`` or ``"standin"``."""
        return self.board.kind

    def meta(self) -> dict[str, Any]:
        """Metadata of the simulated rig for the dataset."""
        st = self.status
        return {
            "rig": "simulated",
            "board": {**self.board.info(), "firmware_version": list(st.version)},
            "firmware_version": f"{st.version[0]}.{st.version[1]}",
            "firmware_status": {
                "uptime_s": st.uptime_s,
                "watchdog_timeout_s": st.watchdog_timeout_s,
                "max_duty": st.max_duty,
                "bad_frames": st.bad_frames,
                "watchdog_trips": st.watchdog_trips,
            },
            "simulation": {
                **self.settings,
                "substeps": self.plant.substeps,
                "true_particle": asdict(self.system.particle),
                "model_particle": asdict(self.system.model_particle),
                "true_to_model_force": self.true_to_model_force(),
                "supply_voltage_v": self.coils.supply_voltage,
            },
            "camera": self.camera.info(),
            "calibration": asdict(self.calibration),
            "coils": self.coils.to_dict(),
        }

    def true_to_model_force(self) -> float:
        """Ratio of the true coil force to the controller's model of it (the mismatch), 1.

        Evaluated with the +x coil at 1 A at the centre (the ratio is the same
        everywhere: the core factor scales the field, χm the particle's
        magnetic coefficient).
        """
        from magcarrier.rig.run.session import model_force

        xy, i = np.zeros(2), np.array([1.0, 0.0, 0.0, 0.0])
        true = self.system.plant.force(xy, i)
        return float(true[0] / model_force(self.system)(i, xy)[0])

    def tracker(self, calibration: Any = None) -> Any:
        """The rig's force-driven tracker on the controller's model (:func:`~magcarrier.rig.run.session.rig_tracker`).

        Its latency is the host's belief: ``calibration.latency_frames`` when a
        calibration is given, else the options' ``latency_frames`` (a ``truth``'s
        latency is not known to the host).
        """
        from magcarrier.rig.run.session import rig_tracker

        delay = self.options.latency_frames if calibration is None else calibration.latency_frames
        return rig_tracker(
            self.system,
            delay_frames=delay,
            fps=self.camera.fps,
            pixel_size=self.calibration.pixel_size,
        )

    def loop_coils(self, calibration: Any = None) -> CoilCalibration:
        """The coil calibration the host uses: the rig's, through ``calibration``'s gains if given."""
        return self.coils if calibration is None else calibration.coils(self.coils)

    def build_loop(
        self,
        trajectory: Any,
        controller: Any,
        *,
        recorder: Any = None,
        config: Any = None,
        on_status: Callable[[Any], None] | None = None,
        tracker: Any = None,
        link: Any = None,
        calibration: Any = None,
    ) -> Any:
        """The host control loop on this rig's camera and link (:func:`~magcarrier.rig.run.session.build_loop`).

        ``link`` replaces the rig's link (fault-injection tests wrap it);
        ``calibration`` (a :class:`~magcarrier.rig.calibration.plant_calibration.PlantCalibration`)
        puts its per-coil gains between the model and the drivers
        (:meth:`loop_coils`) and its latency into the tracker.
        """
        from magcarrier.rig.run.session import build_loop

        return build_loop(
            camera=self.camera,
            link=link if link is not None else self.link,
            trajectory=trajectory,
            controller=controller,
            calibration=self.calibration,
            system=self.system,
            coils=self.loop_coils(calibration),
            config=config,
            recorder=recorder,
            tracker=tracker if tracker is not None else self.tracker(calibration),
            mode=self.mode,
            on_status=on_status,
        )

    def close(self) -> None:
        """Stop the camera, close the link (the firmware's watchdog is left to act) and the board."""
        if self.camera is not None:
            self.camera.close()
        if self.link is not None:
            with contextlib.suppress(Exception):
                self.link.close()
        self.board.close()

    def __enter__(self) -> SimRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
