"""The simulated rig: simulated plant, simulated camera, and a board speaking the real protocol.

``magcarrier rig run --sim`` runs the unchanged host loop
(:class:`magcarrier.rig.loop.ControlLoop`, the real
:class:`magcarrier.rig.link.FirmwareLink` over a pseudo-terminal) against

* a **board**: the real firmware ``.elf`` running in the AVR simulator
  (:class:`magcarrier.rig.simboard.SimBoard`) when simavr and the built
  firmware are available, otherwise the pure-Python stand-in
  (:class:`magcarrier.rig.standin.StandInBoard`) that speaks the same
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
* a **camera**: :class:`magcarrier.rig.cameras.SimulatedCamera` rendering the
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
from dataclasses import asdict
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.rig.coil_calibration import CoilCalibration
from magcarrier.validation import ParameterError, require, require_int
from magcarrier.vision.pixel_calibration import require_point

__all__ = [
    "RIG_MISMATCH",
    "Board",
    "BoardUnavailable",
    "SimPlant",
    "SimRig",
    "SimavrBoard",
    "make_renderer",
    "open_board",
    "sim_coils",
    "simavr_available",
]


class BoardUnavailable(RuntimeError):
    """The requested simulated board cannot be started here."""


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
    from magcarrier.rig.standin import StandInBoard

    return StandInBoard(**kwargs)


class SimavrBoard:
    """The real firmware in the AVR simulator (:class:`magcarrier.rig.simboard.SimBoard`).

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
        from magcarrier.rig.simboard import SimBoard, SimBoardError

        try:
            self.board = SimBoard(**kwargs).start()
        except SimBoardError as err:
            raise BoardUnavailable(str(err)) from None
        self.port = self.board.port

    def applied_duties(self) -> NDArray[np.float64]:
        """Duties on the simulated enable pins (the firmware's 8-bit PWM), (4,)."""
        return self.board.pins().duties

    def pins(self) -> Any:
        """Latest :class:`~magcarrier.rig.simboard.PinState`."""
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
    """Whether the AVR simulator and the firmware can run here."""
    from magcarrier.rig.simboard import SimBoard

    return SimBoard.available()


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


class SimRig:
    """Board, link, plant and camera of one simulated-rig run (a context manager).

    Parameters
    ----------
    trajectory : magcarrier.planning.trajectory.Trajectory
        Reference; the particle starts at its start unless ``start`` is given.
    board : {"auto", "simavr", "standin"}
        Which board runs the protocol (see :func:`open_board`).
    fps : float
        Camera frame rate, frames/s.
    realtime : bool
        Pace the camera in wall time (like the real rig) or run lockstep.
    seed : int
        Seed of the rendered scene, the sensor noise and the Brownian motion.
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
        :data:`RIG_MISMATCH`; ``None``: none).
    latency_frames : int
        Camera latency, frames (default 1).
    start : array_like, shape (2,), optional
        Initial true position, m.
    drop, hide : callable, optional
        Camera faults (see :class:`~magcarrier.rig.cameras.SimulatedCamera`).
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
    """

    def __init__(
        self,
        trajectory: Any,
        *,
        board: BoardKind = "auto",
        fps: float = 30.0,
        realtime: bool = False,
        seed: int = 0,
        model: Literal["full", "paper"] = "full",
        mode: Literal["paper", "force"] = "paper",
        meniscus: bool = True,
        brownian: bool = True,
        core_factor: float | None = None,
        mismatch: Any = RIG_MISMATCH,
        latency_frames: int = 1,
        start: ArrayLike | None = None,
        drop: Callable[[int], bool] | None = None,
        hide: Callable[[int], bool] | None = None,
        duration_s: float | None = None,
        coils: CoilCalibration | None = None,
        render_config: Any = None,
        link_timeout_s: float = 0.1,
    ) -> None:
        from magcarrier.control.disturbances import Disturbances, Meniscus
        from magcarrier.control.simulator import System, physical_core_factor
        from magcarrier.rig.cameras import SimulatedCamera
        from magcarrier.rig.link import FirmwareLink
        from magcarrier.vision.render import RenderConfig

        cf = physical_core_factor() if core_factor is None else float(core_factor)
        self.settings = {
            "fps": fps,
            "realtime": realtime,
            "seed": seed,
            "model": model,
            "mode": mode,
            "meniscus": meniscus,
            "brownian": brownian,
            "core_factor": cf,
            "mismatch": None if mismatch is None else asdict(mismatch),
            "latency_frames": latency_frames,
            "detector": "magcarrier.vision.detect on rendered frames",
        }
        self.mode = mode
        self.coils = coils if coils is not None else sim_coils()
        self.system = System.build(model, mode, core_factor=cf, mismatch=mismatch)
        self.render_config = render_config if render_config is not None else RenderConfig()
        self.calibration = self.render_config.calibration
        self.board: Any = open_board(board)
        self.link: Any = None
        self.camera: Any = None
        try:
            self.link = FirmwareLink.open(self.board.port, timeout=link_timeout_s)
            self.status = self.link.status()
            self.disturbances = Disturbances(
                meniscus=Meniscus() if meniscus else None, brownian=brownian
            )
            start_xy = trajectory.pos[0] if start is None else start
            self.plant = SimPlant(
                self.system,
                start_xy,
                self.board.applied_duties,
                self.coils,
                disturbances=self.disturbances,
                seed=seed,
            )
            self.renderer = make_renderer(self.render_config, seed)
            self.camera = SimulatedCamera(
                self.plant,
                self.renderer,
                fps=fps,
                realtime=realtime,
                drop=drop,
                hide=hide,
                duration_s=duration_s,
                latency_frames=latency_frames,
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
        from magcarrier.rig.session import model_force

        xy, i = np.zeros(2), np.array([1.0, 0.0, 0.0, 0.0])
        true = self.system.plant.force(xy, i)
        return float(true[0] / model_force(self.system)(i, xy)[0])

    def tracker(self) -> Any:
        """The rig's force-driven tracker on the controller's model (:func:`~magcarrier.rig.session.rig_tracker`)."""
        from magcarrier.rig.session import rig_tracker

        return rig_tracker(
            self.system,
            delay_frames=self.camera.latency_frames,
            fps=self.camera.fps,
            pixel_size=self.calibration.pixel_size,
        )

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
    ) -> Any:
        """The host control loop on this rig's camera and link (:func:`~magcarrier.rig.session.build_loop`).

        ``link`` replaces the rig's link (fault-injection tests wrap it).
        """
        from magcarrier.rig.session import build_loop

        return build_loop(
            camera=self.camera,
            link=link if link is not None else self.link,
            trajectory=trajectory,
            controller=controller,
            calibration=self.calibration,
            system=self.system,
            coils=self.coils,
            config=config,
            recorder=recorder,
            tracker=tracker if tracker is not None else self.tracker(),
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
