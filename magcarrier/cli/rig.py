"""``magcarrier rig check|run|replay``: the lab rig (or its simulation) from the command line.

* ``rig check --port PORT --camera CAM`` (or ``--sim``): firmware version and
  status, one frame, and whether the particle is in view.
* ``rig run --scene SCENE --controller anpid --speed M_PER_S (--port PORT --camera CAM | --sim)
  [--name NAME] [--out DIR]``: one closed-loop run with a live status line on stderr; prints
  the dataset folder at the end. Without ``--out`` the datasets go to ``data/rig`` in a
  source checkout and to the user data folder outside one
  (:func:`magcarrier.cli.paths.user_rig_dir`, ``~/.local/share/magcarrier/rig``), said on
  stderr. The speed, durations and seed are bounded as in ``simulate``
  (:mod:`magcarrier.control.run_limits`); ``--gains`` takes a rig gain file
  (:func:`magcarrier.rig.run.session.read_rig_gains`). The simulated rig is rig-like by default
  (:mod:`magcarrier.rig.boards.simulated_rig`); ``--core-factor``, ``--no-meniscus``,
  ``--no-brownian``, ``--no-mismatch``, ``--latency-frames`` and ``--ideal``
  switch its imperfections, and ``meta.json`` records them.
* ``rig replay DATASET [--plot out.png]``: ISE per axis, steady-state error
  and the tracking figure of a recorded run; the table is checked against the run's data
  dictionary ``columns.json`` (:func:`magcarrier.rig.run.dataset.load`).
* ``rig calibrate (--sim [--truth FILE] | --port PORT --camera CAM | --dataset DIR |
  --field FILE.csv)``: measure the plant and write a calibration file
  (:mod:`magcarrier.cli._rig_calibrate`); ``rig run --calibration FILE`` uses it,
  ``rig run --sim --truth FILE`` simulates it as the true plant.
* ``--view [--view-port N]`` on ``run`` and ``calibrate``: a live view of the run on
  ``http://127.0.0.1:N/`` with a Stop button (:mod:`magcarrier.rig.run.live_view`).

Errors a user can fix (wrong or busy port, no camera, no particle in view,
firmware version mismatch, bad arguments) are one line on stderr with a
non-zero exit code, no traceback, and the coils switched off. The options and the rig
plumbing this module shares with ``rig calibrate`` are in :mod:`magcarrier.cli.common`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from magcarrier.cli import CommandError
from magcarrier.cli.common import (
    StatusLine,
    check_devices,
    check_version,
    device_options,
    hardware_meta,
    imperfection_options,
    load_calibration_file,
    non_negative_int,
    one_line,
    open_hardware,
    open_link,
    open_sim_rig,
    positive,
    run_viewed,
    safe_stop,
    sim_options,
    view_options,
)
from magcarrier.cli.paths import PLOT, check_output_file, prepare_parent, report_written, rig_out
from magcarrier.control.run_limits import MAX_SEED

__all__ = ["register"]

EXIT_RUN_FAILED = 3
"""Exit code of a run that ended without reaching the goal."""

EXIT_NOT_CLEAN = 4
"""Exit code of a run that reached the goal while the coils went off unexpectedly
(``reached_with_faults``), and of ``replay`` refusing a dataset that is not complete."""


def register(subparsers: Any) -> None:
    """Add the ``rig`` command and its sub-commands."""
    ap = subparsers.add_parser("rig", help="drive the lab rig or its simulation")
    sub = ap.add_subparsers(dest="rig_command", required=True, metavar="ACTION")

    chk = sub.add_parser("check", help="firmware status, one frame, particle in view?")
    device_options(chk)
    chk.set_defaults(func=_check)

    run = sub.add_parser("run", help="one closed-loop run, recorded as a dataset")
    device_options(run)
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
        "--speed", type=positive("--speed"), required=True, help="average reference speed, m/s"
    )
    run.add_argument(
        "--gains",
        help="rig gain file (JSON, SI: data/gains/rig.json's layout) overriding its gains",
    )
    run.add_argument("--name", default=None, help="run name (default: scene-controller)")
    run.add_argument(
        "--out",
        default=None,
        help="folder of the run datasets (default: data/rig in a source checkout, else "
        "~/.local/share/magcarrier/rig, or $XDG_DATA_HOME/magcarrier/rig)",
    )
    run.add_argument(
        "--seed",
        type=non_negative_int("--seed", MAX_SEED),
        default=0,
        help="simulation seed (--sim)",
    )
    run.add_argument(
        "--lockstep",
        action="store_true",
        help="--sim: render the next frame as soon as the loop is ready (faster than real time)",
    )
    run.add_argument(
        "--max-duration", type=positive("--max-duration"), help="stop after this many s"
    )
    run.add_argument(
        "--lost-limit", type=positive("--lost-limit"), default=1.0, help="coils off after s lost"
    )
    run.add_argument("--pixel-size", type=positive("--pixel-size"), help="camera m/px (hardware)")
    imperfection_options(run)
    run.add_argument("--quiet", action="store_true", help="no live status line")
    run.set_defaults(func=_run)

    # the measured plant: the host's model (--calibration) or the simulated rig's truth
    run.add_argument(
        "--calibration", help="plant calibration file (rig calibrate) for the host's model"
    )
    run.add_argument("--truth", help="--sim: the simulated rig's true plant (a calibration file)")
    view_options(run)

    from magcarrier.cli import _rig_calibrate

    _rig_calibrate.register(sub)  # between run and replay in --help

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


# -- helpers -----------------------------------------------------------------------------


def _scene(spec: str) -> Any:
    """The scene of ``--scene``: a file, or a name found by
    :func:`~magcarrier.planning.scene.scene_path`; every failure as one line."""
    from magcarrier.planning.scene import Scene, scene_path

    path = Path(spec)
    if not path.exists() and not spec.endswith(".toml"):
        try:
            path = scene_path(spec)
        except FileNotFoundError as err:
            raise CommandError(f"no scene file {spec}: {one_line(err)}") from None
    if path.is_dir():
        raise CommandError(f"--scene {spec}: is a folder, expected a scene TOML file or name")
    if not path.is_file():
        raise CommandError(f"no scene file {spec}")
    try:
        return Scene.load(path)
    except (ValueError, OSError, KeyError) as err:
        raise CommandError(f"scene {spec}: {one_line(err)}") from None


# -- check -------------------------------------------------------------------------------


def _check(args: argparse.Namespace) -> int:
    check_devices(args)
    from magcarrier.rig.run.cameras import CameraError
    from magcarrier.vision.detect import detect

    if args.sim:
        from magcarrier.planning.trajectory import Trajectory

        rig = open_sim_rig(Trajectory.hold((0.0, 0.0)), board=args.board, fps=args.fps)
        link, camera, cal, closer = rig.link, rig.camera, rig.calibration, rig.close
        where = f"simulated rig ({rig.kind} board on {rig.board.port})"
    else:
        from magcarrier.rig.run.cameras import open_camera
        from magcarrier.vision.pixel_calibration import Calibration

        link = open_link(args.port)
        try:
            camera = open_camera(args.camera, fps=args.fps)
        except CameraError as err:
            safe_stop(link)
            link.close()
            raise CommandError(f"camera {args.camera}: {one_line(err)}") from None
        cal = Calibration()

        def closer() -> None:
            camera.close()
            link.close()

        where = f"port {args.port}, camera {args.camera}"
    try:
        status = link.status()
        check_version(status)
        print(f"rig: {where}")
        print(
            f"firmware {status.version[0]}.{status.version[1]}, uptime {status.uptime_s:.1f} s, "
            f"bad frames {status.bad_frames}, watchdog trips {status.watchdog_trips}, "
            f"watchdog {status.watchdog_timeout_s * 1e3:.0f} ms, max duty {status.max_duty:.3f}"
        )
        try:
            frame = camera.read(2.0)
        except CameraError as err:
            raise CommandError(f"camera: {one_line(err)}") from None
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
        safe_stop(link)
        closer()


# -- run ---------------------------------------------------------------------------------


def _check_sizes(args: argparse.Namespace) -> None:
    """The run's speed and durations within :mod:`magcarrier.control.run_limits`' bounds (the
    same as ``simulate``'s and a sweep spec's), before any work."""
    from magcarrier.control.run_limits import check_duration, check_speed
    from magcarrier.validation import ParameterError

    try:
        check_speed("--speed", args.speed)
        check_duration("--lost-limit", args.lost_limit)
        if args.max_duration is not None:
            check_duration("--max-duration", args.max_duration)
    except ParameterError as err:
        raise CommandError(one_line(err)) from None


def _sim_only(args: argparse.Namespace, flags: tuple[str, ...]) -> None:
    """Refuse options of the simulated rig given for the real one, and ``--pixel-size`` (the
    real camera's) with ``--sim``: they would otherwise be ignored without a word."""
    for flag in flags:
        value = getattr(args, flag.lstrip("-").replace("-", "_"))
        if flag == "--pixel-size":
            if args.sim and value is not None:
                raise CommandError("--pixel-size applies to the real rig's camera, not --sim")
        elif not args.sim and value not in (None, False):
            raise CommandError(f"{flag} applies to the simulated rig (--sim) only")


def _run(args: argparse.Namespace) -> int:
    check_devices(args)
    _sim_only(args, ("--truth", "--lockstep", "--pixel-size"))
    _check_sizes(args)
    from magcarrier.exceptions import GainFileError
    from magcarrier.rig.run.loop import LoopConfig
    from magcarrier.rig.run.session import (
        RIG_GAINS_NOTE,
        controller_meta,
        plan_reference,
        rig_controller,
    )
    from magcarrier.validation import ParameterError

    args.out = rig_out(args.out)
    if args.gains and args.controller == "mpc":
        raise CommandError(
            f"--gains {args.gains}: the MPC takes no rig gain file (its parameters are "
            "magcarrier.rig.run.session.rig_controller's)"
        )
    if args.gains and Path(args.gains).is_dir():
        raise CommandError(f"--gains {args.gains}: is a folder, expected a rig gain file (JSON)")
    calibration = load_calibration_file("--calibration", args.calibration)
    truth = load_calibration_file("--truth", args.truth)
    scene = _scene(args.scene)
    name = _run_name(args.name, scene.name, args.controller)
    try:
        controller = rig_controller(args.controller, args.gains)
    except GainFileError as err:
        raise CommandError(f"--gains {one_line(err)}") from None
    except ParameterError as err:
        raise CommandError(one_line(err)) from None
    try:
        plan, trajectory = plan_reference(scene, args.speed)
        config = LoopConfig(lost_limit_s=args.lost_limit, max_duration_s=args.max_duration)
    except ParameterError as err:
        raise CommandError(one_line(err)) from None
    status_line = None if args.quiet else StatusLine()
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
            "gains_from": args.gains or "magcarrier.rig.run.session.RIG_GAINS",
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
        result = _run_sim(
            args, trajectory, controller, config, name, meta, status_line, calibration, truth
        )
    else:
        result = _run_hw(args, trajectory, controller, config, name, meta, status_line, calibration)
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
    from magcarrier.rig.run.dataset import Recorder

    rec = Recorder(args.out, name, {**meta, "tracker": tracker.info()})
    loop = make_loop({"recorder": rec, "tracker": tracker})
    return run_viewed(args, loop, meta.get("scene"))


def _run_sim(args, trajectory, controller, config, name, meta, status_line, calibration, truth):
    rig = open_sim_rig(
        trajectory,
        board=args.board,
        fps=args.fps,
        realtime=not args.lockstep,
        seed=args.seed,
        **sim_options(args),
        **({} if truth is None else {"truth": truth}),
    )
    try:
        check_version(rig.status)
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


def _run_hw(args, trajectory, controller, config, name, meta, status_line, calibration):
    from magcarrier.rig.link.coil_calibration import CoilCalibration
    from magcarrier.rig.run.session import build_loop, rig_system, rig_tracker

    with open_hardware(args) as (link, status, camera, first, cal, pixel_source):
        coils = CoilCalibration.from_spec()
        delay = 0
        if calibration is not None:
            coils, delay = calibration.coils(coils), calibration.latency_frames
        system = rig_system()
        hw_meta = hardware_meta(args, status, camera, cal, pixel_source, coils)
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


# -- replay ------------------------------------------------------------------------------


def _replay(args: argparse.Namespace) -> int:
    from magcarrier.rig.run.dataset import DatasetError, load
    from magcarrier.rig.run.run_info import run_metrics

    if args.plot:
        check_output_file("--plot", args.plot, PLOT)
    try:
        ds = load(args.dataset)
    except DatasetError as err:
        code = EXIT_NOT_CLEAN if err.state == "corrupt" else 2
        raise CommandError(one_line(err), code) from None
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
        from magcarrier.reporting.sections.rig_tracking import replay_figure

        fig = replay_figure(ds, scene)
        created = prepare_parent(args.plot)
        fig.savefig(args.plot, dpi=130, bbox_inches="tight")
        report_written("figure", args.plot, created)
    return 0 if ds.complete else EXIT_NOT_CLEAN
