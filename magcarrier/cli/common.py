"""What the ``magcarrier`` sub-commands share (this module is not a sub-command).

* argument types: :func:`non_negative_int`, :func:`positive`;
* a sub-command run on its own (``python -m magcarrier.cli.NAME``): :func:`run_alone`;
* a scene named on the command line: :func:`load_scene`; a plant calibration file:
  :func:`load_calibration_file`;
* errors as one line: :func:`one_line`;
* the options of the rig commands (``rig check|run|calibrate``): :func:`device_options`,
  :func:`imperfection_options`, :func:`view_options`, and reading them back:
  :func:`check_devices`, :func:`sim_options`;
* the rig's plumbing: the real rig opened and closed with the coils off
  (:func:`open_hardware`, :func:`open_link`, :func:`safe_stop`, :func:`hardware_meta`),
  the simulated rig (:func:`open_sim_rig`), the firmware version check
  (:func:`check_version`), the live status line (:class:`StatusLine`) and the live view
  (:func:`run_viewed`).

Every failure a user can fix is raised as :class:`~magcarrier.exceptions.CommandError`
(one line; the dispatcher :func:`magcarrier.cli.main` prints it and exits with its code).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

from magcarrier.exceptions import CommandError

__all__ = [
    "StatusLine",
    "add_subcommand",
    "check_devices",
    "check_version",
    "device_options",
    "hardware_meta",
    "imperfection_options",
    "int_at_least",
    "load_calibration_file",
    "load_scene",
    "non_negative_int",
    "one_line",
    "open_hardware",
    "open_link",
    "open_sim_rig",
    "positive",
    "run_alone",
    "run_viewed",
    "safe_stop",
    "sim_options",
    "view_options",
]


# -- argument types ----------------------------------------------------------------------


def non_negative_int(flag: str, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse ``type`` for an integer >= 0 (and <= ``maximum``), naming ``flag``.

    Parameters
    ----------
    flag : str
        The option as the user types it (``"--seed"``), quoted in the error message.
    maximum : int, optional
        Largest value accepted (a seed: :data:`magcarrier.control.run_limits.MAX_SEED`).

    Returns
    -------
    callable
        ``str -> int``, raising :class:`argparse.ArgumentTypeError` for anything else.

    Examples
    --------
    >>> non_negative_int("--seed")("3")
    3
    """
    return int_at_least(flag, 0, maximum)


def int_at_least(flag: str, minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse ``type`` for an integer >= ``minimum`` (and <= ``maximum``), naming ``flag``.

    Parameters
    ----------
    flag : str
        The option as the user types it (``"--jobs"``), quoted in the error message.
    minimum : int
        Smallest value accepted.
    maximum : int, optional
        Largest value accepted.

    Returns
    -------
    callable
        ``str -> int``, raising :class:`argparse.ArgumentTypeError` for anything else.

    Examples
    --------
    >>> int_at_least("--jobs", 1)("2")
    2
    """

    def parse(text: str) -> int:
        try:
            v: int | None = int(text)
        except ValueError:
            v = None
        if v is None or v < minimum:
            raise argparse.ArgumentTypeError(
                f"{flag} must be an integer >= {minimum}, got {text!r}"
            )
        if maximum is not None and v > maximum:
            raise argparse.ArgumentTypeError(
                f"{flag} must be an integer <= {maximum}, got {text!r}"
            )
        return v

    return parse


def positive(flag: str) -> Callable[[str], float]:
    """An argparse ``type`` for a finite number > 0, naming ``flag`` in its message.

    Parameters
    ----------
    flag : str
        The option as the user types it (``"--fps"``), quoted in the error message.

    Returns
    -------
    callable
        ``str -> float``, raising :class:`argparse.ArgumentTypeError` for anything else.

    Examples
    --------
    >>> positive("--fps")("30")
    30.0
    """

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be a number, got {text!r}") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"{flag} must be > 0, got {text!r}")
        return v

    return parse


def add_subcommand(
    subparsers: argparse._SubParsersAction,
    name: str,
    help_text: str,
    description: str,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    handler: Callable[[argparse.Namespace], int],
) -> argparse.ArgumentParser:
    """Add one sub-command: its parser, its options and its handler.

    The ``register`` of every sub-command module that is also a ``python -m`` entry point
    (``figures``, ``tune``, ``adapt``, ``ablate``, ``mpc``) is this one call.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The dispatcher's sub-command table.
    name : str
        The sub-command (``magcarrier NAME``).
    help_text : str
        Its one line in ``magcarrier --help``.
    description : str
        Its ``--help`` description.
    add_arguments : callable
        Adds its options to a parser.
    handler : callable
        Its ``func(args) -> int``.

    Returns
    -------
    argparse.ArgumentParser
        The sub-command's parser.
    """
    ap = subparsers.add_parser(name, help=help_text, description=description)
    add_arguments(ap)
    ap.set_defaults(func=handler)
    return ap


def run_alone(
    prog: str,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    handler: Callable[[argparse.Namespace], int],
    argv: list[str] | None = None,
    **parser_options: Any,
) -> int:
    """Run a sub-command without the dispatcher: its options on a parser of its own.

    For the modules that are also ``python -m magcarrier.cli.NAME`` (what the Makefile
    calls); errors are not turned into one line here, as they are by
    :func:`magcarrier.cli.main`.

    Parameters
    ----------
    prog : str
        Program name in the usage line (``"python -m magcarrier.cli.figures"``).
    add_arguments : callable
        Adds the sub-command's options to a parser.
    handler : callable
        The sub-command's ``func(args) -> int``.
    argv : list of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).
    **parser_options
        Further :class:`argparse.ArgumentParser` arguments (``description``, ...).

    Returns
    -------
    int
        The handler's exit code.
    """
    ap = argparse.ArgumentParser(prog=prog, **parser_options)
    add_arguments(ap)
    return handler(ap.parse_args(argv))


def one_line(err: BaseException) -> str:
    """``str(err)`` with its line breaks and runs of blanks as single spaces.

    Parameters
    ----------
    err : BaseException
        The error to report.

    Examples
    --------
    >>> one_line(ValueError("bad\\n   value"))
    'bad value'
    """
    return " ".join(str(err).split())


def load_scene(spec: str | Path) -> Any:
    """The scene of a ``SCENE`` argument (``plan``, ``simulate``): a file or a shipped name.

    Parameters
    ----------
    spec : str or Path
        A scene TOML file, or a name looked up by
        :func:`magcarrier.planning.scene.find_scene`.

    Returns
    -------
    Scene
        The loaded scene.

    Raises
    ------
    CommandError
        Exit code 2, when no such file or scene exists (the message names where it looked).
    ValueError
        From :meth:`~magcarrier.planning.scene.Scene.load` on a bad scene file (the
        dispatcher reports it as one line, exit code 2).
    """
    from magcarrier.planning.scene import Scene, find_scene

    try:
        file = find_scene(spec)
    except FileNotFoundError as err:
        raise CommandError(str(err), 2) from None
    return Scene.load(file)


def load_calibration_file(flag: str, path: str | None) -> Any:
    """A plant calibration file (``rig calibrate``) named by ``flag``, or None; errors as one
    line naming the option and the file.

    Parameters
    ----------
    flag : str
        The option (``"--calibration"``, ``"--truth"``).
    path : str or None
        The file (None or empty: no calibration).

    Returns
    -------
    PlantCalibration or None
        (:class:`~magcarrier.rig.calibration.plant_calibration.PlantCalibration`).

    Raises
    ------
    CommandError
        Exit code 2 on a folder, a missing, unreadable or invalid file.
    """
    if not path:
        return None
    from magcarrier.rig.calibration.plant_calibration import load_calibration

    if Path(path).is_dir():
        raise CommandError(f"{flag} {path}: is a folder, expected a calibration JSON file")
    try:
        return load_calibration(path)
    except (ValueError, KeyError, TypeError, AttributeError) as err:  # incl. ParameterError
        what = f"missing entry {err}" if isinstance(err, KeyError) else one_line(err)
        raise CommandError(f"{flag} {path}: not a valid calibration file ({what})") from None


# -- the rig commands' options -----------------------------------------------------------


def device_options(
    p: argparse.ArgumentParser, sim_help: str = "use the simulated rig instead"
) -> None:
    """``--port``, ``--camera``, ``--sim``, ``--board`` and ``--fps`` of a rig command.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The sub-command's parser.
    sim_help : str
        Help text of ``--sim``.
    """
    p.add_argument("--port", help="serial port of the Arduino (e.g. /dev/ttyACM0)")
    p.add_argument("--camera", help="camera index, device, video file or frame folder")
    p.add_argument("--sim", action="store_true", help=sim_help)
    p.add_argument(
        "--board",
        choices=("auto", "simavr", "standin"),
        default="auto",
        help="simulated board: real firmware in simavr, the Python stand-in, or auto",
    )
    p.add_argument("--fps", type=positive("--fps"), default=30.0, help="camera frames/s")


def check_devices(args: argparse.Namespace) -> None:
    """Check that the arguments name one rig: ``--sim``, or both ``--port`` and ``--camera``.

    Parameters
    ----------
    args : argparse.Namespace
        ``sim``, ``port`` and ``camera``.

    Raises
    ------
    CommandError
        When both kinds or an incomplete pair are given.
    """
    if args.sim:
        if args.port or args.camera:
            raise CommandError("give either --sim or --port and --camera, not both")
        return
    missing = [f for f in ("port", "camera") if not getattr(args, f)]
    if missing:
        raise CommandError(
            "needs " + " and ".join(f"--{m}" for m in missing) + " (or --sim for the simulated rig)"
        )


def imperfection_options(p: argparse.ArgumentParser, *, gains: bool = True) -> None:
    """The simulated rig's imperfections (all on by default, see
    :mod:`magcarrier.rig.boards.simulated_rig`), as an argument group of ``p``.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The sub-command's parser.
    gains : bool
        Whether the command takes ``--gains`` (``rig run``; the ``--core-factor`` help then
        says when to give it).
    """
    g = p.add_argument_group("simulated rig (--sim)")
    hint = (
        "; the default gains are for 'physical' (the particle is ~300x more responsive at "
        "μr = 100: give --gains)"
        if gains
        else ""
    )
    g.add_argument(
        "--core-factor",
        default="physical",
        type=_core_factor,
        help="coil core factor: 'physical' (≈5.7, default), 'paper' (bare μr = 100) or a number"
        + hint,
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
    return text if text in ("physical", "paper") else positive("--core-factor")(text)


def sim_options(args: argparse.Namespace) -> dict[str, Any]:
    """:class:`~magcarrier.rig.boards.simulated_rig.SimRig` keyword arguments from the
    switches of :func:`imperfection_options`.

    Parameters
    ----------
    args : argparse.Namespace
        ``core_factor``, ``ideal``, ``no_meniscus``, ``no_brownian``, ``no_mismatch`` and
        ``latency_frames``.

    Returns
    -------
    dict
        ``core_factor`` (None: the physical one), ``meniscus``, ``brownian``,
        ``latency_frames`` and, when the true plant is the model, ``mismatch=None``.
    """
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


def view_options(p: argparse.ArgumentParser) -> None:
    """``--view`` (a live view of the run in the browser) and its port and host.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The sub-command's parser.
    """
    p.add_argument("--view", action="store_true", help="serve a live view of the run (browser)")
    p.add_argument("--view-port", type=int, default=8765, help="live view TCP port (0: any free)")
    p.add_argument(
        "--view-host", default="127.0.0.1", help="live view interface (default loopback only)"
    )


# -- the rig -----------------------------------------------------------------------------


def check_version(status: Any) -> None:
    """Refuse firmware whose protocol version the host does not speak.

    The major version must be the host's and the minor at least the host's.

    Parameters
    ----------
    status : Status
        The firmware's STATUS (:class:`~magcarrier.rig.link.link.Status`).

    Raises
    ------
    CommandError
        On a mismatch, saying to flash the firmware of this checkout.
    """
    from magcarrier.rig.link.protocol import SPEC

    want = tuple(SPEC.protocol["version"])
    got = tuple(status.version)
    if got[0] != want[0] or got[1] < want[1]:
        raise CommandError(
            f"firmware version {got[0]}.{got[1]} does not match the host's protocol "
            f"{want[0]}.{want[1]}: flash the firmware built from this checkout (make firmware)"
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


def open_link(port: str) -> Any:
    """The firmware link on ``port``, after checking in words that the port can be opened.

    Parameters
    ----------
    port : str
        Serial device (``/dev/ttyACM0``) or a pyserial URL.

    Returns
    -------
    FirmwareLink
        The open link (:class:`~magcarrier.rig.link.link.FirmwareLink`).

    Raises
    ------
    CommandError
        On a missing, forbidden or busy port, or a board that does not answer.
    """
    from magcarrier.rig.link.link import FirmwareLink, LinkError

    _probe_port(port)
    try:
        return FirmwareLink.open(port)
    except LinkError as err:
        raise CommandError(f"serial port {port}: {one_line(err)}") from None


def safe_stop(link: Any) -> None:
    """Switch the coils off if the board still listens (never raises).

    Parameters
    ----------
    link : FirmwareLink
        The link, in whatever state.
    """
    with contextlib.suppress(Exception):
        link.stop()


def _camera_and_pixels(args: argparse.Namespace, link: Any) -> tuple[Any, Any, Any, Any, str]:
    """Check the firmware, open the camera, take its first frame and the pixel calibration
    (see :func:`open_hardware`); the camera is closed again when this raises."""
    from magcarrier.rig.run.cameras import CameraError, open_camera
    from magcarrier.vision.detect import detect
    from magcarrier.vision.pixel_calibration import Calibration

    status = link.status()
    check_version(status)
    try:
        camera = open_camera(args.camera, fps=args.fps)
    except CameraError as err:
        raise CommandError(f"camera {args.camera}: {one_line(err)}") from None
    try:
        try:
            first = camera.read(2.0)
        except CameraError as err:
            raise CommandError(f"camera {args.camera}: {one_line(err)}") from None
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


@contextlib.contextmanager
def open_hardware(args: argparse.Namespace) -> Iterator[tuple[Any, Any, Any, Any, Any, str]]:
    """The real rig, for ``rig run`` and ``rig calibrate``: the link checked, the camera
    open, its first frame and the pixel calibration; on leaving, the coils off and both closed.

    Without ``--pixel-size`` the pixel size comes from the detected particle and a warning
    says so.

    Parameters
    ----------
    args : argparse.Namespace
        ``port``, ``camera``, ``fps`` and ``pixel_size`` (m/px or None).

    Yields
    ------
    link, status, camera, first, calibration, pixel_source
        The open :class:`~magcarrier.rig.link.link.FirmwareLink`, the firmware STATUS, the
        open camera, its first frame, the
        :class:`~magcarrier.vision.pixel_calibration.Calibration` and where its pixel size
        came from (for ``meta.json``).

    Raises
    ------
    CommandError
        On a port that cannot be opened, a firmware version mismatch, a camera that gives
        no frame, or no particle in view (the coils are switched off and the link closed).
    """
    link = open_link(args.port)
    camera = None
    try:
        status, camera, first, cal, pixel_source = _camera_and_pixels(args, link)
        yield link, status, camera, first, cal, pixel_source
    finally:
        safe_stop(link)  # coils off while the link is still open
        if camera is not None:
            camera.close()
        link.close()


def hardware_meta(
    args: argparse.Namespace, status: Any, camera: Any, calibration: Any, pixel_source: str,
    coils: Any,
) -> dict[str, Any]:  # fmt: skip
    """The ``meta.json`` entries of a run on the real rig.

    Parameters
    ----------
    args : argparse.Namespace
        ``port``.
    status : Status
        The firmware's STATUS (its version is recorded).
    camera : Camera
        The open camera (its ``info()`` is recorded).
    calibration : Calibration
        The pixel calibration.
    pixel_source : str
        Where its pixel size came from.
    coils : CoilCalibration
        The coil calibration the host uses.

    Returns
    -------
    dict
        ``rig``, ``board``, ``firmware_version``, ``camera``, ``calibration``,
        ``pixel_size_source`` and ``coils``.
    """
    from dataclasses import asdict

    return {
        "rig": "hardware",
        "board": {"kind": "arduino-uno", "port": args.port},
        "firmware_version": f"{status.version[0]}.{status.version[1]}",
        "camera": camera.info(),
        "calibration": asdict(calibration),
        "pixel_size_source": pixel_source,
        "coils": coils.to_dict(),
    }


def open_sim_rig(trajectory: Any, **kwargs: Any) -> Any:
    """The simulated rig, a board that cannot be started reported as one line.

    Parameters
    ----------
    trajectory : Trajectory
        The reference the simulated particle starts on.
    **kwargs
        Further :class:`~magcarrier.rig.boards.simulated_rig.SimRig` arguments.

    Returns
    -------
    SimRig
        The running simulated rig (the caller closes it).

    Raises
    ------
    CommandError
        When the requested board is unavailable.

    Notes
    -----
    With ``board="auto"`` (the default) where the simavr harness cannot be built or run
    (an installed wheel, no AVR toolchain), the rig runs on the Python stand-in board and
    one line on stderr says so.
    """
    from magcarrier.rig.boards.simulated_rig import BoardUnavailable, SimRig

    try:
        rig = SimRig(trajectory, **kwargs)
    except BoardUnavailable as err:
        raise CommandError(one_line(err)) from None
    if kwargs.get("board", "auto") == "auto" and rig.kind == "standin":
        print(
            "notice: the simavr harness is not available here (no built rig/simavr and "
            "firmware): the simulated rig runs on the Python stand-in board "
            "(--board standin chooses it, --board simavr requires the firmware)",
            file=sys.stderr,
        )
    return rig


class StatusLine:
    """Writes a throttled one-line status to stderr (``\\r``-updated on a terminal).

    Parameters
    ----------
    period_s : float
        Shortest time between two lines, s (rows in between are skipped).
    """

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
        """End the line on a terminal (the next output starts on its own line)."""
        if self.wrote and self.tty:
            sys.stderr.write("\n")


def run_viewed(args: argparse.Namespace, loop: Any, scene: Any = None) -> Any:
    """Run ``loop``, with the live view when ``--view`` was given.

    Parameters
    ----------
    args : argparse.Namespace
        ``view``, ``view_port`` and ``view_host`` (:func:`view_options`).
    loop : ControlLoop
        The built closed loop (:class:`~magcarrier.rig.run.loop.ControlLoop`).
    scene : dict, optional
        The scene (as in ``meta.json``) whose obstacles the view draws.

    Returns
    -------
    LoopResult
        What ``loop.run()`` returns (:class:`~magcarrier.rig.run.loop.LoopResult`).
    """
    if not getattr(args, "view", False):
        return loop.run()
    from magcarrier.rig.run.live_view import LiveView, attach, scene_obstacles
    from magcarrier.validation import ParameterError

    try:
        view = LiveView(args.view_port, args.view_host, obstacles=scene_obstacles(scene))
    except ParameterError as err:
        raise CommandError(one_line(err)) from None
    print(f"live view: {view.url}", file=sys.stderr, flush=True)
    try:
        result = attach(loop, view).run()
        view.finish(result.outcome)
        return result
    finally:
        view.close()
