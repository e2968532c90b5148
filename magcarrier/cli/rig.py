"""``magcarrier rig check|run|replay``: the lab rig (or its simulation) from the command line.

* ``rig check --port PORT --camera CAM`` (or ``--sim``): firmware version and
  status, one frame, and whether the particle is in view.
* ``rig run --scene SCENE --controller anpid --speed M_PER_S (--port PORT --camera CAM | --sim)
  [--name NAME]``: one closed-loop run with a live status line on stderr; prints
  the dataset folder at the end. The simulated rig is rig-like by default
  (:mod:`magcarrier.rig.simulated_rig`); ``--core-factor``, ``--no-meniscus``,
  ``--no-brownian``, ``--no-mismatch``, ``--latency-frames`` and ``--ideal``
  switch its imperfections, and ``meta.json`` records them.
* ``rig replay DATASET [--plot out.png]``: ISE per axis, steady-state error
  and the tracking figure of a recorded run.
* ``rig calibrate (--sim [--truth FILE] | --port PORT --camera CAM | --dataset DIR |
  --field FILE.csv)``: measure the plant and write a calibration file
  (:mod:`magcarrier.cli._rig_calibrate`); ``rig run --calibration FILE`` uses it,
  ``rig run --sim --truth FILE`` simulates it as the true plant (issue 14).
* ``--view [--view-port N]`` on ``run`` and ``calibrate``: a live view of the run on
  ``http://127.0.0.1:N/`` with a Stop button (:mod:`magcarrier.rig.live_view`).

Errors a user can fix (wrong or busy port, no camera, no particle in view,
firmware version mismatch, bad arguments) are one line on stderr with a
non-zero exit code, no traceback, and the coils switched off.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from magcarrier.cli import CommandError, non_negative_int

__all__ = ["register"]

EXIT_RUN_FAILED = 3
"""Exit code of a run that ended without reaching the goal."""

EXIT_NOT_CLEAN = 4
"""Exit code of a run that reached the goal while the coils went off unexpectedly
(``reached_with_faults``), and of ``replay`` refusing a dataset that is not complete."""


def _positive(kind: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{kind} must be a number, got {text!r}") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"{kind} must be > 0, got {text!r}")
        return v

    return parse


def register(subparsers: Any) -> None:
    """Add the ``rig`` command and its sub-commands."""
    ap = subparsers.add_parser("rig", help="drive the lab rig or its simulation")
    sub = ap.add_subparsers(dest="rig_command", required=True, metavar="ACTION")

    def devices(p: argparse.ArgumentParser) -> None:
        p.add_argument("--port", help="serial port of the Arduino (e.g. /dev/ttyACM0)")
        p.add_argument("--camera", help="camera index, device, video file or frame folder")
        p.add_argument("--sim", action="store_true", help="use the simulated rig instead")
        p.add_argument(
            "--board",
            choices=("auto", "simavr", "standin"),
            default="auto",
            help="simulated board: real firmware in simavr, the Python stand-in, or auto",
        )
        p.add_argument("--fps", type=_positive("--fps"), default=30.0, help="camera frames/s")

    chk = sub.add_parser("check", help="firmware status, one frame, particle in view?")
    devices(chk)
    chk.set_defaults(func=_check)

    run = sub.add_parser("run", help="one closed-loop run, recorded as a dataset")
    devices(run)
    run.add_argument(
        "--scene",
        required=True,
        help="scene TOML file, or a scene name (magcarrier.planning.scene.scene_path)",
    )
    run.add_argument(
        "--controller",
        choices=("pid", "npid", "anpid", "mpc"),
        default="anpid",
        help="controller: PID, non-linear PID, adaptive NPID or model-predictive (OSQP)",
    )
    run.add_argument(
        "--speed", type=_positive("--speed"), required=True, help="average reference speed, m/s"
    )
    run.add_argument("--gains", help="JSON file of controller parameters")
    run.add_argument("--name", default=None, help="run name (default: scene-controller)")
    run.add_argument("--out", default="data/rig", help="folder of the run datasets")
    run.add_argument(
        "--seed", type=non_negative_int("--seed"), default=0, help="simulation seed (--sim)"
    )
    run.add_argument(
        "--lockstep",
        action="store_true",
        help="--sim: render the next frame as soon as the loop is ready (faster than real time)",
    )
    run.add_argument(
        "--max-duration", type=_positive("--max-duration"), help="stop after this many s"
    )
    run.add_argument(
        "--lost-limit", type=_positive("--lost-limit"), default=1.0, help="coils off after s lost"
    )
    run.add_argument("--pixel-size", type=_positive("--pixel-size"), help="camera m/px (hardware)")
    _imperfections(run)
    run.add_argument("--quiet", action="store_true", help="no live status line")
    run.set_defaults(func=_run)

    run.add_argument(  # issue 14 (H14): plant calibration
        "--calibration", help="plant calibration file (rig calibrate) for the host's model"
    )
    run.add_argument("--truth", help="--sim: the simulated rig's true plant (a calibration file)")
    _view_options(run)  # issue 14 (H14): live view

    from magcarrier.cli import _rig_calibrate  # issue 14 (H14): rig calibrate

    _rig_calibrate.register(sub)

    rep = sub.add_parser("replay", help="metrics and tracking figure of a recorded run")
    rep.add_argument("dataset", help="run folder (data/rig/<UTC time>-<name>)")
    rep.add_argument("--plot", help="write the tracking figure to this PNG")
    rep.add_argument("--scene", help="scene TOML to draw (default: the one in the metadata)")
    rep.add_argument(
        "--allow-incomplete",
        action="store_true",
        help="replay a dataset that is not complete (interrupted, killed, truncated), every "
        "line marked with its state; without it such a dataset is refused (exit 4)",
    )
    rep.set_defaults(func=_replay)


def _imperfections(p: argparse.ArgumentParser) -> None:
    """The simulated rig's imperfections (all on by default, see magcarrier.rig.simulated_rig)."""
    g = p.add_argument_group("simulated rig (--sim)")
    g.add_argument(
        "--core-factor",
        default="physical",
        type=_core_factor,
        help="coil core factor: 'physical' (≈5.7, default), 'paper' (bare μr = 100) or a number; "
        "the default gains are for 'physical' (the particle is ~300x more responsive at μr = 100: "
        "give --gains)",
    )
    g.add_argument("--no-meniscus", action="store_true", help="no wall meniscus force")
    g.add_argument("--no-brownian", action="store_true", help="no Brownian motion")
    g.add_argument(
        "--no-mismatch", action="store_true", help="the true plant equals the controller's model"
    )
    g.add_argument(
        "--latency-frames", type=int, default=1, choices=range(11), metavar="N",
        help="camera latency in frames, 0-10 (default 1)",
    )  # fmt: skip
    g.add_argument(
        "--ideal",
        action="store_true",
        help="meniscus, Brownian motion, mismatch and latency off: a sterile rig "
        "(the core factor stays as given)",
    )


def _core_factor(text: str) -> str | float:
    """``--core-factor``: ``"physical"``, ``"paper"`` or a positive number."""
    return text if text in ("physical", "paper") else _positive("--core-factor")(text)


def _sim_options(args: argparse.Namespace) -> dict[str, Any]:
    """SimRig keyword arguments from the imperfection switches."""
    from magcarrier.physics.coil import Coil

    cf = args.core_factor
    core = {"physical": None, "paper": Coil().core_factor}.get(cf, cf)  # type: ignore[call-overload]
    ideal = args.ideal
    opts: dict[str, Any] = {
        "core_factor": core,
        "meniscus": not (ideal or args.no_meniscus),
        "brownian": not (ideal or args.no_brownian),
        "latency_frames": 0 if ideal else args.latency_frames,
    }
    if ideal or args.no_mismatch:
        opts["mismatch"] = None
    return opts


# -- helpers -----------------------------------------------------------------------------


def _devices(args: argparse.Namespace) -> None:
    if args.sim:
        if args.port or args.camera:
            raise CommandError("give either --sim or --port and --camera, not both")
        return
    missing = [f for f in ("port", "camera") if not getattr(args, f)]
    if missing:
        raise CommandError(
            "needs " + " and ".join(f"--{m}" for m in missing) + " (or --sim for the simulated rig)"
        )


def _probe_port(port: str) -> None:
    """Fail early, in words, on a missing, forbidden or busy serial port."""
    import errno
    import fcntl
    import os

    if "://" in port:  # a pyserial URL: nothing to probe
        return
    if not os.path.exists(port):
        raise CommandError(f"serial port {port}: no such device (is the Arduino plugged in?)")
    try:
        fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except PermissionError:
        raise CommandError(
            f"serial port {port}: permission denied (add yourself to the dialout group)"
        ) from None
    except OSError as err:
        raise CommandError(f"serial port {port}: {err.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise CommandError(
                f"serial port {port}: busy (another program holds it: close the serial "
                "monitor or the other magcarrier)"
            ) from None
    finally:
        os.close(fd)  # releases the probe's lock


def _open_link(port: str) -> Any:
    from magcarrier.rig.link import FirmwareLink, LinkError

    _probe_port(port)
    try:
        return FirmwareLink.open(port)
    except LinkError as err:
        raise CommandError(f"serial port {port}: {_one_line(err)}") from None


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def _check_version(status: Any) -> None:
    from magcarrier.rig.protocol import SPEC

    want = tuple(SPEC.protocol["version"])
    got = tuple(status.version)
    if got[0] != want[0] or got[1] < want[1]:
        raise CommandError(
            f"firmware version {got[0]}.{got[1]} does not match the host's protocol "
            f"{want[0]}.{want[1]}: flash the firmware built from this checkout (make firmware)"
        )


def _scene(spec: str) -> Any:
    from magcarrier.planning.scene import Scene, scene_path

    path = Path(spec)
    if not path.exists() and not spec.endswith(".toml"):
        try:
            path = scene_path(spec)
        except FileNotFoundError as err:
            raise CommandError(f"no scene file {spec}: {_one_line(err)}") from None
    if path.is_dir():
        raise CommandError(f"--scene {spec}: is a folder, expected a scene TOML file or name")
    if not path.is_file():
        raise CommandError(f"no scene file {spec}")
    try:
        return Scene.load(path)
    except (ValueError, OSError, KeyError) as err:
        raise CommandError(f"scene {spec}: {_one_line(err)}") from None


def _safe_stop(link: Any) -> None:
    with contextlib.suppress(Exception):  # coils off if the board still listens
        link.stop()


# -- check -------------------------------------------------------------------------------


def _check(args: argparse.Namespace) -> int:
    _devices(args)
    from magcarrier.rig.cameras import CameraError
    from magcarrier.vision.detect import detect

    if args.sim:
        from magcarrier.planning.trajectory import Trajectory
        from magcarrier.rig.simulated_rig import BoardUnavailable, SimRig

        try:
            rig = SimRig(Trajectory.hold((0.0, 0.0)), board=args.board, fps=args.fps)
        except BoardUnavailable as err:
            raise CommandError(_one_line(err)) from None
        link, camera, cal, closer = rig.link, rig.camera, rig.calibration, rig.close
        where = f"simulated rig ({rig.kind} board on {rig.board.port})"
    else:
        from magcarrier.rig.cameras import open_camera
        from magcarrier.vision.pixel_calibration import Calibration

        link = _open_link(args.port)
        try:
            camera = open_camera(args.camera, fps=args.fps)
        except CameraError as err:
            _safe_stop(link)
            link.close()
            raise CommandError(f"camera {args.camera}: {_one_line(err)}") from None
        cal = Calibration()

        def closer() -> None:
            camera.close()
            link.close()

        where = f"port {args.port}, camera {args.camera}"
    try:
        status = link.status()
        _check_version(status)
        print(f"rig: {where}")
        print(
            f"firmware {status.version[0]}.{status.version[1]}, uptime {status.uptime_s:.1f} s, "
            f"bad frames {status.bad_frames}, watchdog trips {status.watchdog_trips}, "
            f"watchdog {status.watchdog_timeout_s * 1e3:.0f} ms, max duty {status.max_duty:.3f}"
        )
        try:
            frame = camera.read(2.0)
        except CameraError as err:
            raise CommandError(f"camera: {_one_line(err)}") from None
        if frame is None:
            raise CommandError("camera: no frame (end of stream)")
        h, w = frame.image.shape[:2]
        print(f"frame {frame.index}: {w}x{h} px")
        det = detect(frame.image)
        if det is None:
            raise CommandError("no particle in view: check focus, illumination and the ROI")
        xy = cal.to_world([det.x, det.y])
        print(
            f"particle at ({det.x:.2f}, {det.y:.2f}) px = ({xy[0] * 1e3:.4f}, {xy[1] * 1e3:.4f}) mm, "
            f"radius {det.radius:.2f} px, quality {det.quality:.2f}"
        )
        return 0
    finally:
        _safe_stop(link)
        closer()


# -- run ---------------------------------------------------------------------------------


class _StatusLine:
    """Writes a throttled one-line status to stderr (``\\r``-updated on a terminal)."""

    def __init__(self, period_s: float = 0.2) -> None:
        self.period_s = period_s
        self._last = -math.inf
        self.tty = sys.stderr.isatty()
        self.wrote = False

    def __call__(self, row: Mapping[str, Any]) -> None:
        now = time.monotonic()
        if now - self._last < self.period_s:
            return
        self._last = now
        ex, ey = row.get("err_x_m"), row.get("err_y_m")
        err = math.hypot(ex, ey) * 1e6 if ex is not None and ey is not None else math.nan
        cur = [row.get(f"i_{k}_A", 0.0) * 1e3 for k in ("px", "mx", "py", "my")]
        line = (
            f"frame {row['frame_index']:5d}  t {row['t_s']:6.2f} s  "
            f"pos ({row.get('est_x_m', math.nan) * 1e3:+.3f}, {row.get('est_y_m', math.nan) * 1e3:+.3f}) mm  "
            f"err {err:6.1f} µm  I [{', '.join(f'{c:5.1f}' for c in cur)}] mA  "
            f"latency {row['latency_s'] * 1e3:5.2f} ms"
        )
        sys.stderr.write(("\r" + line) if self.tty else (line + "\n"))
        sys.stderr.flush()
        self.wrote = True

    def end(self) -> None:
        if self.wrote and self.tty:
            sys.stderr.write("\n")


def _run(args: argparse.Namespace) -> int:
    _devices(args)
    from magcarrier.rig.loop import LoopConfig
    from magcarrier.rig.session import (
        RIG_GAINS_NOTE,
        controller_meta,
        plan_reference,
        rig_controller,
    )
    from magcarrier.validation import ParameterError

    scene = _scene(args.scene)
    name = _run_name(args.name, scene.name, args.controller)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {out}: is a file, expected a folder for the run datasets")
    try:
        controller = rig_controller(args.controller, args.gains)
        plan, trajectory = plan_reference(scene, args.speed)
        config = LoopConfig(lost_limit_s=args.lost_limit, max_duration_s=args.max_duration)
    except ParameterError as err:
        raise CommandError(_one_line(err)) from None
    status_line = None if args.quiet else _StatusLine()
    calibration = _load_calibration(args.calibration)  # issue 14 (H14)
    meta = {
        "scene": scene.to_dict(),
        "scene_file": str(args.scene),
        "plan": {
            "status": plan.status,
            "length_m": plan.length,
            "iterations": plan.iterations,
            "min_clearance_m": plan.min_clearance,
        },
        "reference": {
            "speed_m_s": args.speed,
            "duration_s": trajectory.duration,
            "length_m": trajectory.length,
        },
        "controller": {
            **controller_meta(controller, "paper"),
            "gains_from": args.gains or "magcarrier.rig.session.RIG_GAINS",
            "gains_choice": None if args.gains else RIG_GAINS_NOTE,
        },
        "loop": {
            "lost_limit_s": config.lost_limit_s,
            "goal_tolerance_m": config.goal_tolerance,
            "settle_s": config.settle_s,
        },
        "command": " ".join(sys.argv),
        "plant_calibration": None if calibration is None else calibration.to_dict(),
    }
    if args.sim:
        result = _run_sim(args, trajectory, controller, config, name, meta, status_line)
    else:
        result = _run_hw(args, trajectory, controller, config, name, meta, status_line)
    if status_line is not None:
        status_line.end()
    if result.path is not None:
        print(result.path)
    s = result.summary
    p50, p99 = s.get("latency_p50_s"), s.get("latency_p99_s")
    lat = "" if p50 is None else f", latency p50 {p50 * 1e3:.2f} ms p99 {p99 * 1e3:.2f} ms"
    print(
        f"outcome {result.outcome}: {result.frames} frames, {s.get('dropped_frames', 0)} dropped{lat}",
        file=sys.stderr,
    )
    if result.outcome == "aborted":
        raise CommandError(f"run aborted: {result.error}; rows so far in {result.path}", 1)
    if result.outcome in ("interrupted", "terminated"):
        return 130 if result.outcome == "interrupted" else 143
    if result.outcome == "reached_with_faults":
        events = ", ".join(f"{k} {v}" for k, v in s.get("events", {}).items())
        print(
            f"the coils went off unexpectedly during the run ({events}): not a clean run",
            file=sys.stderr,
        )
        return EXIT_NOT_CLEAN
    return 0 if result.outcome == "reached" else EXIT_RUN_FAILED


def _run_name(given: str | None, scene_name: str, controller: str) -> str:
    """``--name`` checked, or ``<scene>-<controller>`` made safe for a folder name."""
    import re
    import unicodedata

    if given is not None:
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}", given):
            raise CommandError(
                f"--name {given!r}: use 1-64 ASCII letters, digits, '.', '_' or '-' "
                "(starting with a letter or digit)"
            )
        return given
    ascii_name = unicodedata.normalize("NFKD", scene_name).encode("ascii", "ignore").decode()
    slug = re.sub(r"[^A-Za-z0-9._-]+", "-", ascii_name).strip("-._") or "scene"
    return f"{slug[: 63 - len(controller) - 1]}-{controller}"


class _FirstFrameAgain:
    """A camera whose first ``read`` returns a frame already taken (the one the
    calibration used), re-timed to its re-delivery so that it is recorded like any other."""

    def __init__(self, camera: Any, first: Any) -> None:
        self._camera = camera
        self._first = first

    def read(self, timeout_s: float = 1.0) -> Any:
        if self._first is not None:
            from dataclasses import replace

            frame, self._first = self._first, None
            return replace(frame, arrival=time.perf_counter())
        return self._camera.read(timeout_s)

    def __getattr__(self, name: str) -> Any:  # fps, dropped, info(), close() ...
        return getattr(self._camera, name)


def _record_and_run(args, name, meta, tracker, make_loop):
    """Start the dataset (with the tracker's settings) and run the loop ``make_loop(common)``."""
    from magcarrier.rig.dataset import Recorder

    rec = Recorder(args.out, name, {**meta, "tracker": tracker.info()})
    loop = make_loop({"recorder": rec, "tracker": tracker})
    return _run_viewed(args, loop, meta.get("scene"))  # issue 14 (H14): --view


def _view_options(p: argparse.ArgumentParser) -> None:
    """``--view`` and its port/host (issue 14)."""
    p.add_argument("--view", action="store_true", help="serve a live view of the run (browser)")
    p.add_argument("--view-port", type=int, default=8765, help="live view TCP port (0: any free)")
    p.add_argument(
        "--view-host", default="127.0.0.1", help="live view interface (default loopback only)"
    )


def _run_viewed(args: argparse.Namespace, loop: Any, scene: Any = None) -> Any:
    """Run ``loop``, with the live view when ``--view`` was given (issue 14)."""
    if not getattr(args, "view", False):
        return loop.run()
    from magcarrier.rig.live_view import LiveView, attach, scene_obstacles
    from magcarrier.validation import ParameterError

    try:
        view = LiveView(args.view_port, args.view_host, obstacles=scene_obstacles(scene))
    except ParameterError as err:
        raise CommandError(_one_line(err)) from None
    print(f"live view: {view.url}", file=sys.stderr, flush=True)
    try:
        result = attach(loop, view).run()
        view.finish(result.outcome)
        return result
    finally:
        view.close()


def _run_sim(args, trajectory, controller, config, name, meta, status_line):
    from magcarrier.rig.simulated_rig import BoardUnavailable, SimRig

    calibration = _load_calibration(args.calibration)  # issue 14 (H14)
    truth = _load_calibration(args.truth)
    try:
        rig = SimRig(
            trajectory,
            board=args.board,
            fps=args.fps,
            realtime=not args.lockstep,
            seed=args.seed,
            **_sim_options(args),
            **({} if truth is None else {"truth": truth}),
        )
    except BoardUnavailable as err:
        raise CommandError(_one_line(err)) from None
    try:
        _check_version(rig.status)
        return _record_and_run(
            args,
            name,
            {**meta, **rig.meta()},
            rig.tracker(calibration),
            lambda common: rig.build_loop(
                trajectory,
                controller,
                config=config,
                on_status=status_line,
                calibration=calibration,
                **common,
            ),
        )
    finally:
        rig.close()


def _open_hardware(args: argparse.Namespace, link: Any) -> tuple[Any, Any, Any, Any, str]:
    """Check the firmware, open the camera, take its first frame and the pixel calibration.

    Shared by ``rig run`` and ``rig calibrate`` on the real rig. Without ``--pixel-size`` the
    pixel size comes from the detected particle and a warning says so.

    Parameters
    ----------
    args : argparse.Namespace
        ``camera``, ``fps`` and ``pixel_size`` (m/px or None).
    link : FirmwareLink
        The open link.

    Returns
    -------
    status, camera, first, calibration, pixel_source
        The firmware STATUS, the open camera, its first frame, the
        :class:`~magcarrier.vision.pixel_calibration.Calibration` and where its pixel size
        came from (for ``meta.json``).

    Raises
    ------
    CommandError
        When the camera gives no frame or no particle is in view (the camera is closed).
    """
    from magcarrier.rig.cameras import CameraError, open_camera
    from magcarrier.vision.detect import detect
    from magcarrier.vision.pixel_calibration import Calibration

    status = link.status()
    _check_version(status)
    try:
        camera = open_camera(args.camera, fps=args.fps)
    except CameraError as err:
        raise CommandError(f"camera {args.camera}: {_one_line(err)}") from None
    try:
        try:
            first = camera.read(2.0)
        except CameraError as err:
            raise CommandError(f"camera {args.camera}: {_one_line(err)}") from None
        if first is None:
            raise CommandError(f"camera {args.camera}: no frame")
        det = detect(first.image)
        if det is None:
            raise CommandError("no particle in view: check focus, illumination and the ROI")
    except BaseException:
        camera.close()
        raise
    h, w = first.image.shape[:2]
    if args.pixel_size:
        return (
            status,
            camera,
            first,
            Calibration(pixel_size=args.pixel_size, width=w, height=h),
            "--pixel-size",
        )
    cal = Calibration.from_particle(det.radius, width=w, height=h)
    print(
        f"warning: no --pixel-size given: {cal.pixel_size * 1e6:.3f} µm/px from the "
        f"detected particle ({det.radius:.2f} px radius, nominal diameter); give "
        "--pixel-size M_PER_PX from a calibration target for measured positions",
        file=sys.stderr,
    )
    source = (
        f"default: the detected particle's radius ({det.radius:.2f} px) and its nominal diameter"
    )
    return status, camera, first, cal, source


def _run_hw(args, trajectory, controller, config, name, meta, status_line):
    from dataclasses import asdict

    from magcarrier.rig.coil_calibration import CoilCalibration
    from magcarrier.rig.session import build_loop, rig_system, rig_tracker

    link = _open_link(args.port)
    camera = None
    try:
        status, camera, first, cal, pixel_source = _open_hardware(args, link)
        coils = CoilCalibration.from_spec()
        calibration = _load_calibration(args.calibration)  # issue 14 (H14)
        delay = 0
        if calibration is not None:
            coils, delay = calibration.coils(coils), calibration.latency_frames
        system = rig_system()
        hw_meta = {
            "rig": "hardware",
            "board": {"kind": "arduino-uno", "port": args.port},
            "firmware_version": f"{status.version[0]}.{status.version[1]}",
            "camera": camera.info(),
            "calibration": asdict(cal),
            "pixel_size_source": pixel_source,
            "coils": coils.to_dict(),
        }
        cam = _FirstFrameAgain(camera, first)  # the calibration's frame is the run's first
        return _record_and_run(
            args,
            name,
            {**meta, **hw_meta},
            rig_tracker(system, delay_frames=delay, fps=cam.fps, pixel_size=cal.pixel_size),
            lambda common: build_loop(
                camera=cam, link=link, trajectory=trajectory, controller=controller,
                calibration=cal, system=system, coils=coils, config=config,
                on_status=status_line, **common,
            ),
        )  # fmt: skip
    finally:
        _safe_stop(link)
        if camera is not None:
            camera.close()
        link.close()


def _load_calibration(path: str | None) -> Any:
    """A plant calibration file (issue 14), or None; errors as one line."""
    if not path:
        return None
    from magcarrier.rig.plant_calibration import load_calibration
    from magcarrier.validation import ParameterError

    try:
        return load_calibration(path)
    except ParameterError as err:
        raise CommandError(f"calibration {path}: {_one_line(err)}") from None


# -- replay ------------------------------------------------------------------------------


def _replay(args: argparse.Namespace) -> int:
    from magcarrier.experiments.rig_tracking import run_metrics
    from magcarrier.rig.dataset import DatasetError, load

    try:
        ds = load(args.dataset)
    except DatasetError as err:
        code = EXIT_NOT_CLEAN if err.state == "corrupt" else 2
        raise CommandError(_one_line(err), code) from None
    if not ds.complete and not args.allow_incomplete:
        raise CommandError(
            f"dataset {ds.path} is {ds.state}: {ds.state_reason}; not replayed "
            "(--allow-incomplete replays it marked as such)",
            EXIT_NOT_CLEAN,
        )
    mark = "" if ds.complete else f"[{ds.state.upper()}] "
    scene = _scene(args.scene) if args.scene else None
    m = run_metrics(ds, scene)
    print(f"{mark}dataset {ds.path} ({ds.n_rows} frames, outcome {ds.outcome}, {ds.state})")
    if not ds.complete:
        print(f"{mark}{ds.state_reason}: the numbers below are not those of a whole run")
    print(f"{mark}ISE x {m['ise_x_mm2s']:.4g} mm²·s, ISE y {m['ise_y_mm2s']:.4g} mm²·s")
    print(f"{mark}steady-state error {m['sse_um']:.3g} µm, max deviation {m['max_dev_um']:.3g} µm")
    if m.get("latency_p99_ms") is not None:
        lockstep = "" if m["paced_in_real_time"] else " (lockstep run: not a real-time latency)"
        print(
            f"{mark}loop latency p50 {m['latency_p50_ms']:.2f} ms, "
            f"p99 {m['latency_p99_ms']:.2f} ms{lockstep}, dropped frames {m['dropped_frames']}"
        )
    counts = ds.event_counts()
    if counts:
        print(f"{mark}events: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    if args.plot:
        from magcarrier.experiments.rig_tracking import replay_figure

        fig = replay_figure(ds, scene)
        out = Path(args.plot)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=130, bbox_inches="tight")
        print(f"figure: {out}")
    return 0 if ds.complete else EXIT_NOT_CLEAN
