"""``magcarrier rig calibrate``: measure the rig's plant and write a calibration file.

* ``rig calibrate --sim [--truth FILE] [--lockstep]`` or ``--port PORT --camera CAM``:
  runs the calibration protocol (:mod:`magcarrier.rig.calibration_protocol`) through
  the ordinary loop and recorder (a dataset with ``kind: calibration``), fits the plant
  (:func:`magcarrier.rig.plant_fit.fit_plant`) and writes the calibration JSON
  (default ``<dataset>/calibration.json``) that ``rig run --calibration FILE`` uses
  and that ``rig run --sim --truth FILE`` takes as the simulated rig's true plant.
* ``rig calibrate --dataset DATASET``: fit an already recorded calibration run.
* ``rig calibrate --field FILE.csv``: the gaussmeter path, fitting each coil's core
  factor to measured fields with the exact coil model
  (:func:`magcarrier.rig.field_fit.fit_field`).

``--plot PNG`` writes the fit's figure (fitted factors, residuals).
Registered by :mod:`magcarrier.cli.rig` (``register(sub)`` on its sub-parsers); the leading
underscore keeps :func:`magcarrier.cli.build_parser` from registering it as a top-level command.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from magcarrier.cli import CommandError

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add ``calibrate`` to the ``rig`` command's sub-parsers."""
    from magcarrier.cli.rig import _imperfections, _positive, _view_options

    p = sub.add_parser("calibrate", help="measure the plant (coil factors, latency, drift)")
    p.add_argument("--port", help="serial port of the Arduino (e.g. /dev/ttyACM0)")
    p.add_argument("--camera", help="camera index, device, video file or frame folder")
    p.add_argument("--sim", action="store_true", help="calibrate the simulated rig")
    p.add_argument(
        "--board",
        choices=("auto", "simavr", "standin"),
        default="auto",
        help="simulated board: real firmware in simavr, the Python stand-in, or auto",
    )
    p.add_argument("--fps", type=_positive("--fps"), default=30.0, help="camera frames/s")
    p.add_argument("--truth", help="--sim: the simulated rig's true plant (a calibration file)")
    p.add_argument("--seed", type=int, default=0, help="simulation seed (--sim)")
    p.add_argument("--lockstep", action="store_true", help="--sim: faster than real time")
    p.add_argument("--pixel-size", type=_positive("--pixel-size"), help="camera m/px (hardware)")
    p.add_argument("--out", default="data/rig", help="folder of the run datasets")
    p.add_argument("--name", default="calibration", help="run name")
    p.add_argument(
        "--output", help="calibration file to write (default <dataset>/calibration.json)"
    )
    p.add_argument("--dataset", help="fit this recorded calibration run instead of running one")
    p.add_argument("--field", help="gaussmeter CSV: fit each coil's core factor to it")
    p.add_argument("--plot", help="write the fit's figure to this PNG")
    p.add_argument(
        "--currents",
        type=_positive("--currents"),
        nargs="+",
        help="pulse currents, A (default 0.15 0.25)",
    )
    p.add_argument("--pulse", type=_positive("--pulse"), help="pulse length, s (default 0.5)")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    _view_options(p)
    _imperfections(p)
    p.set_defaults(func=_calibrate)


def _protocol(args: argparse.Namespace) -> Any:
    from magcarrier.rig.calibration_protocol import CalibrationProtocol

    kw: dict[str, Any] = {}
    if args.currents:
        kw["currents"] = tuple(args.currents)
    if args.pulse:
        kw["pulse_s"] = args.pulse
    return CalibrationProtocol(**kw)


def _calibrate(args: argparse.Namespace) -> int:
    from magcarrier.cli.rig import _one_line
    from magcarrier.rig.plant_fit import CalibrationDataError, fit_plant
    from magcarrier.validation import ParameterError

    if args.field:
        return _field(args)
    try:
        if args.dataset:
            path = Path(args.dataset)
        else:
            path = _record(args, _protocol(args))
        fit = fit_plant(path)
    except (CalibrationDataError, ParameterError) as err:
        raise CommandError(_one_line(err)) from None
    out = Path(args.output) if args.output else path / "calibration.json"
    fit.calibration.save(out)
    _print_fit(fit)
    if args.plot:
        from magcarrier.plotting.rig_calibration import plot_calibration_fit

        fig = plot_calibration_fit(fit)
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=130, bbox_inches="tight")
        print(f"figure: {args.plot}", file=sys.stderr)
    print(out)
    return 0 if fit.verdict != "poor" else 3


def _print_fit(fit: Any) -> None:
    from magcarrier.rig.plant_fit import COIL_LABELS

    c = fit.calibration
    se = c.core_factors_se or (float("nan"),) * 4
    for label, v, s in zip(COIL_LABELS, c.core_factors, se, strict=True):
        print(f"coil {label}: core factor {v:.4g} ± {s:.2g} (model {c.model_core_factor:.4g})",
              file=sys.stderr)  # fmt: skip
    print(
        f"latency {c.latency_frames} frames (next best cost {fit.latency_margin:.3g}x), "
        f"drift at centre ({c.drift_velocity[0] * 1e6:+.2f}, {c.drift_velocity[1] * 1e6:+.2f}) µm/s, "
        f"residual rms {fit.rms_residual * 1e6:.2f} µm/s",
        file=sys.stderr,
    )
    print(f"verdict: {fit.verdict}" + (f" ({'; '.join(fit.problems)})" if fit.problems else ""),
          file=sys.stderr)  # fmt: skip


def _record(args: argparse.Namespace, protocol: Any) -> Path:
    from magcarrier.cli.rig import _devices, _StatusLine
    from magcarrier.rig.calibration_protocol import KIND

    _devices(args)
    status = None if args.quiet else _StatusLine()
    meta = {"kind": KIND, "protocol": protocol.to_dict(), "command": " ".join(sys.argv)}
    run = _record_sim if args.sim else _record_hw
    result = run(args, protocol, meta, status)
    if status is not None:
        status.end()
    print(f"calibration run: outcome {result.outcome}, {result.frames} frames", file=sys.stderr)
    if result.outcome in ("aborted", "interrupted", "terminated"):
        raise CommandError(
            f"calibration run {result.outcome}: {result.error}; rows in {result.path}"
        )
    return Path(result.path)


def _loop_parts(protocol: Any) -> tuple[Any, Any, Any]:
    from magcarrier.rig.calibration_protocol import ProtocolController, calibration_loop_config

    return protocol.reference(), ProtocolController(protocol), calibration_loop_config(protocol)


def _record_sim(args: argparse.Namespace, protocol: Any, meta: dict, status: Any) -> Any:
    from magcarrier.cli.rig import _check_version, _one_line, _run_viewed, _sim_options
    from magcarrier.rig.calibration_protocol import DetectionTracker
    from magcarrier.rig.dataset import Recorder
    from magcarrier.rig.plant_calibration import load_calibration
    from magcarrier.rig.simulated_rig import BoardUnavailable, SimRig

    opts = _sim_options(args)
    if args.truth:
        opts["truth"] = load_calibration(args.truth)
    traj, controller, config = _loop_parts(protocol)
    try:
        if args.lockstep:  # lockstep: no wall-time watchdog trips from a loaded machine
            opts.update(watchdog_timeout_s=2.0, link_timeout_s=0.5)
        rig = SimRig(traj, board=args.board, fps=args.fps, realtime=not args.lockstep,
                     seed=args.seed, **opts)  # fmt: skip
    except BoardUnavailable as err:
        raise CommandError(_one_line(err)) from None
    try:
        _check_version(rig.status)
        model = {"core_factor": rig.settings["core_factor"]}
        rec = Recorder(args.out, args.name, {**meta, **rig.meta(), "model": model})
        loop = rig.build_loop(traj, controller, recorder=rec, config=config, on_status=status,
                              tracker=DetectionTracker())  # fmt: skip
        return _run_viewed(args, loop)
    finally:
        rig.close()


def _record_hw(args: argparse.Namespace, protocol: Any, meta: dict, status: Any) -> Any:
    from dataclasses import asdict

    from magcarrier.cli.rig import _open_hardware, _open_link, _run_viewed, _safe_stop
    from magcarrier.control.simulator import physical_core_factor
    from magcarrier.rig.calibration_protocol import DetectionTracker
    from magcarrier.rig.coil_calibration import CoilCalibration
    from magcarrier.rig.dataset import Recorder
    from magcarrier.rig.session import build_loop, rig_system

    link = _open_link(args.port)
    camera = None
    try:
        status_fw, camera, _, cal, pixel_source = _open_hardware(args, link)
        coils = CoilCalibration.from_spec()
        system = rig_system()
        traj, controller, config = _loop_parts(protocol)
        hw_meta = {
            "rig": "hardware",
            "board": {"kind": "arduino-uno", "port": args.port},
            "firmware_version": f"{status_fw.version[0]}.{status_fw.version[1]}",
            "camera": camera.info(),
            "calibration": asdict(cal),
            "pixel_size_source": pixel_source,
            "coils": coils.to_dict(),
            "model": {"core_factor": physical_core_factor()},
        }
        rec = Recorder(args.out, args.name, {**meta, **hw_meta})
        loop = build_loop(
            camera=camera, link=link, trajectory=traj, controller=controller, calibration=cal,
            system=system, coils=coils, config=config, recorder=rec,
            tracker=DetectionTracker(),
            on_status=status,
        )  # fmt: skip
        return _run_viewed(args, loop)
    finally:
        _safe_stop(link)
        if camera is not None:
            camera.close()
        link.close()


def _field(args: argparse.Namespace) -> int:
    from magcarrier.cli.rig import _one_line
    from magcarrier.rig.field_fit import fit_field, read_field_csv
    from magcarrier.validation import ParameterError

    try:
        data = read_field_csv(args.field)
        fit = fit_field(data)
    except (ParameterError, ValueError) as err:
        raise CommandError(f"{args.field}: {_one_line(err)}") from None
    for label, v, s, n in zip(fit.labels, fit.core_factors, fit.core_factors_se, fit.counts,
                              strict=True):  # fmt: skip
        print(f"coil {label}: core factor {v:.4g} ± {s:.2g} ({n} readings)", file=sys.stderr)
    print(f"residual rms {fit.rms_residual * 1e3:.3g} mT; verdict: {fit.verdict}", file=sys.stderr)
    out = Path(args.output) if args.output else Path(args.field).with_suffix(".calibration.json")
    fit.save(out)
    if args.plot:
        from magcarrier.plotting.rig_calibration import plot_field_fit

        fig = plot_field_fit(fit)
        fig.savefig(args.plot, dpi=130, bbox_inches="tight")
    print(out)
    return 0 if np.all(np.isfinite(fit.core_factors)) else 3
