"""``magcarrier rig calibrate``: measure the rig's plant and write a calibration file.

* ``rig calibrate --sim [--truth FILE] [--lockstep]`` or ``--port PORT --camera CAM``:
  runs the calibration protocol (:mod:`magcarrier.rig.calibration.calibration_protocol`) through
  the ordinary loop and recorder (a dataset with ``kind: calibration``), fits the plant
  (:func:`magcarrier.rig.calibration.plant_fit.fit_plant`) and writes the calibration JSON
  (default ``<dataset>/calibration.json``) that ``rig run --calibration FILE`` uses
  and that ``rig run --sim --truth FILE`` takes as the simulated rig's true plant.
* ``rig calibrate --dataset DATASET``: fit an already recorded calibration run (a dataset
  whose ``meta.json`` says ``kind: calibration``; a tracking run of ``rig run`` is refused).
* ``rig calibrate --field FILE.csv``: the gaussmeter path, fitting each coil's core
  factor to measured fields with the exact coil model
  (:func:`magcarrier.rig.calibration.field_fit.fit_field`).

``--plot PNG`` writes the fit's figure (fitted factors, residuals). The output files are
checked before any work (:mod:`magcarrier.cli.paths`); without ``--out`` the calibration
run's dataset goes where ``rig run``'s would (``data/rig`` in a checkout, else the user
data folder).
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
    open_sim_rig,
    positive,
    run_viewed,
    sim_options,
    view_options,
)
from magcarrier.cli.paths import (
    JSON,
    PLOT,
    check_output_file,
    prepare_parent,
    report_written,
    rig_out,
)
from magcarrier.control.run_limits import MAX_SEED

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add ``calibrate`` to the ``rig`` command's sub-parsers."""
    p = sub.add_parser("calibrate", help="measure the plant (coil factors, latency, drift)")
    device_options(p, sim_help="calibrate the simulated rig")
    p.add_argument("--truth", help="--sim: the simulated rig's true plant (a calibration file)")
    p.add_argument(
        "--seed",
        type=non_negative_int("--seed", MAX_SEED),
        default=0,
        help="simulation seed (--sim)",
    )
    p.add_argument("--lockstep", action="store_true", help="--sim: faster than real time")
    p.add_argument("--pixel-size", type=positive("--pixel-size"), help="camera m/px (hardware)")
    p.add_argument(
        "--out",
        default=None,
        help="folder of the run datasets (default: data/rig in a source checkout, else "
        "~/.local/share/magcarrier/rig)",
    )
    p.add_argument("--name", default="calibration", help="run name")
    p.add_argument(
        "--output",
        help="calibration file to write, .json (default <dataset>/calibration.json; with "
        "--field FILE.csv: FILE.calibration.json)",
    )
    p.add_argument("--dataset", help="fit this recorded calibration run instead of running one")
    p.add_argument("--field", help="gaussmeter CSV: fit each coil's core factor to it")
    p.add_argument("--plot", help="write the fit's figure to this file (.png, .pdf or .svg)")
    p.add_argument(
        "--currents",
        type=positive("--currents"),
        nargs="+",
        help="pulse currents, A (default 0.15 0.25)",
    )
    p.add_argument("--pulse", type=positive("--pulse"), help="pulse length, s (default 0.5)")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    view_options(p)
    imperfection_options(p, gains=False)
    p.set_defaults(func=_calibrate)


def _protocol(args: argparse.Namespace) -> Any:
    from magcarrier.rig.calibration.calibration_protocol import CalibrationProtocol

    kw: dict[str, Any] = {}
    if args.currents:
        kw["currents"] = tuple(args.currents)
    if args.pulse:
        kw["pulse_s"] = args.pulse
    return CalibrationProtocol(**kw)


def _check_mode(args: argparse.Namespace) -> None:
    """One source of data: a run to record (``--sim`` or ``--port``/``--camera``), a recorded
    one (``--dataset``) or a gaussmeter file (``--field``); the output files checked."""
    given = [
        flag
        for flag, on in (("--dataset", args.dataset), ("--field", args.field))
        if on is not None
    ]
    devices = [f for f in ("--sim", "--port", "--camera") if getattr(args, f[2:])]
    if len(given) > 1 or (given and devices):
        raise CommandError(
            "give one of --dataset, --field or a rig to record on, not "
            + " and ".join(given + devices)
        )
    if given and (args.truth or args.lockstep):
        raise CommandError(f"--truth and --lockstep apply to a run on --sim, not to {given[0]}")
    if args.output is not None:
        check_output_file("--output", args.output, JSON)
    if args.plot is not None:
        check_output_file("--plot", args.plot, PLOT)
    if args.pulse is not None:
        from magcarrier.control.run_limits import check_duration
        from magcarrier.validation import ParameterError

        try:
            check_duration("--pulse", args.pulse)
        except ParameterError as err:
            raise CommandError(one_line(err)) from None


def _calibration_dataset(path: str) -> Path:
    """``--dataset``: a recorded calibration run, refused in one line when it is not one."""
    from magcarrier.rig.calibration.calibration_protocol import KIND
    from magcarrier.rig.run.dataset import DatasetError, load

    try:
        ds = load(path)
    except DatasetError as err:
        raise CommandError(f"--dataset {one_line(err)}") from None
    kind = ds.meta.get("kind")
    if kind != KIND:
        what = "a tracking run (rig run)" if kind is None else f"kind = {kind!r}"
        raise CommandError(
            f"--dataset {path}: not a calibration run (its meta.json has no kind = {KIND!r}: "
            f"{what}); record one with rig calibrate --sim or --port PORT --camera CAM"
        )
    return ds.path


def _calibrate(args: argparse.Namespace) -> int:
    from magcarrier.rig.calibration.plant_fit import CalibrationDataError, fit_plant
    from magcarrier.validation import ParameterError

    _check_mode(args)
    if args.field:
        return _field(args)
    try:
        if args.dataset:
            path = _calibration_dataset(args.dataset)
        else:
            path = _record(args, _protocol(args))
        fit = fit_plant(path)
    except (CalibrationDataError, ParameterError) as err:
        raise CommandError(one_line(err)) from None
    out = Path(args.output) if args.output else path / "calibration.json"
    created = prepare_parent(out)
    fit.calibration.save(out)
    _print_fit(fit)
    if args.plot:
        from magcarrier.plotting.rig_calibration import plot_calibration_fit

        fig = plot_calibration_fit(fit)
        made = prepare_parent(args.plot)
        fig.savefig(args.plot, dpi=130, bbox_inches="tight")
        report_written("figure", args.plot, made)
    report_written("calibration", out, created)
    print(out)
    return 0 if fit.verdict != "poor" else 3


def _print_fit(fit: Any) -> None:
    from magcarrier.rig.calibration.plant_fit import COIL_LABELS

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
    from magcarrier.rig.calibration.calibration_protocol import KIND

    check_devices(args)
    args.out = rig_out(args.out)
    if args.sim and args.pixel_size is not None:
        raise CommandError("--pixel-size applies to the real rig's camera, not --sim")
    if not args.sim and (args.truth or args.lockstep):
        raise CommandError("--truth and --lockstep apply to the simulated rig (--sim) only")
    args.truth_calibration = load_calibration_file("--truth", args.truth)
    status = None if args.quiet else StatusLine()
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
    from magcarrier.rig.calibration.calibration_protocol import (
        ProtocolController,
        calibration_loop_config,
    )

    return protocol.reference(), ProtocolController(protocol), calibration_loop_config(protocol)


def _record_sim(args: argparse.Namespace, protocol: Any, meta: dict, status: Any) -> Any:
    from magcarrier.rig.calibration.calibration_protocol import DetectionTracker
    from magcarrier.rig.run.dataset import Recorder

    opts = sim_options(args)
    if args.truth_calibration is not None:
        opts["truth"] = args.truth_calibration
    traj, controller, config = _loop_parts(protocol)
    if args.lockstep:  # lockstep: no wall-time watchdog trips from a loaded machine
        opts.update(watchdog_timeout_s=2.0, link_timeout_s=0.5)
    rig = open_sim_rig(traj, board=args.board, fps=args.fps, realtime=not args.lockstep,
                       seed=args.seed, **opts)  # fmt: skip
    try:
        check_version(rig.status)
        model = {"core_factor": rig.settings["core_factor"]}
        rec = Recorder(args.out, args.name, {**meta, **rig.meta(), "model": model})
        loop = rig.build_loop(traj, controller, recorder=rec, config=config, on_status=status,
                              tracker=DetectionTracker())  # fmt: skip
        return run_viewed(args, loop)
    finally:
        rig.close()


def _record_hw(args: argparse.Namespace, protocol: Any, meta: dict, status: Any) -> Any:
    from magcarrier.control.simulator import physical_core_factor
    from magcarrier.rig.calibration.calibration_protocol import DetectionTracker
    from magcarrier.rig.link.coil_calibration import CoilCalibration
    from magcarrier.rig.run.dataset import Recorder
    from magcarrier.rig.run.session import build_loop, rig_system

    with open_hardware(args) as (link, status_fw, camera, _, cal, pixel_source):
        coils = CoilCalibration.from_spec()
        system = rig_system()
        traj, controller, config = _loop_parts(protocol)
        hw_meta = {
            **hardware_meta(args, status_fw, camera, cal, pixel_source, coils),
            "model": {"core_factor": physical_core_factor()},
        }
        rec = Recorder(args.out, args.name, {**meta, **hw_meta})
        loop = build_loop(
            camera=camera, link=link, trajectory=traj, controller=controller, calibration=cal,
            system=system, coils=coils, config=config, recorder=rec,
            tracker=DetectionTracker(),
            on_status=status,
        )  # fmt: skip
        return run_viewed(args, loop)


def _field(args: argparse.Namespace) -> int:
    from magcarrier.rig.calibration.field_fit import fit_field, read_field_csv
    from magcarrier.validation import ParameterError

    try:
        data = read_field_csv(args.field)
        fit = fit_field(data)
    except (ParameterError, ValueError, KeyError, OSError) as err:
        raise CommandError(f"--field {args.field}: {one_line(err)}") from None
    for label, v, s, n in zip(fit.labels, fit.core_factors, fit.core_factors_se, fit.counts,
                              strict=True):  # fmt: skip
        print(f"coil {label}: core factor {v:.4g} ± {s:.2g} ({n} readings)", file=sys.stderr)
    print(f"residual rms {fit.rms_residual * 1e3:.3g} mT; verdict: {fit.verdict}", file=sys.stderr)
    out = Path(args.output) if args.output else Path(args.field).with_suffix(".calibration.json")
    created = prepare_parent(out)
    fit.save(out)
    if args.plot:
        from magcarrier.plotting.rig_calibration import plot_field_fit

        fig = plot_field_fit(fit)
        made = prepare_parent(args.plot)
        fig.savefig(args.plot, dpi=130, bbox_inches="tight")
        report_written("figure", args.plot, made)
    report_written("calibration", out, created)
    print(out)
    return 0 if np.all(np.isfinite(fit.core_factors)) else 3
