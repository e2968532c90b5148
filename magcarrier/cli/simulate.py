"""``magcarrier simulate``: plan a scene, track the path in closed loop, print the metrics.

``magcarrier simulate --scene SCENE.toml --controller {pid,npid,anpid,mpc} --speed M_PER_S
[--planner {apf,fmm,grid}] [--gains FILE] [--model {paper,full}] [--meniscus/--no-meniscus]
[--noise-um UM] [--settle S] [--diameter-um UM] [--fps FPS] [--latency-frames N]
[--i-max A] [--seed N] [--max-duration S] [--max-memory-mb MIB] [--json]
[--trace FILE.csv]``

The path is planned with ``--planner`` (APF by default,
:func:`magcarrier.planning.planners.plan`), timed at the average speed (m/s), and tracked
by the chosen controller at ``--fps`` (30 frames/s) with ``--latency-frames`` (1) of camera
latency, on a particle of ``--diameter-um`` (100 µm) under a current limit of ``--i-max``
(:data:`magcarrier.control.allocation.I_MAX`, 2 A): the plant and the controller's model
share them; loop-unit gains are scaled to that particle (its output scale) and the
controller's output is bounded by that limit. The goal tolerance stays 50 µm whatever the
diameter. Gains come from
a gain file (loop units, see :mod:`magcarrier.control.gains`); by default
``data/gains/<controller>_tuned.json`` (NPID: the A-NPID file's non-adaptive part). A file
for another controller kind contributes the parameters the chosen controller has. Every
gain file is checked against the gain-file schema
(:func:`magcarrier.control.gains.load_gains`) before the run: an unknown or missing gain,
or a bad value, is a one-line error naming the file, the field and the value. With
``--json`` one JSON object is printed with ``ise_x_mm2s, ise_y_mm2s, sse_um, max_dev_um,
reached, collided, duration_s, reynolds_max, outcome, message`` (non-finite numbers as
``null``; ``reynolds_max`` is the particle's peak Reynolds number, Eq 11, over the
logged frames, so a lower bound for a stopped run, and above
:data:`magcarrier.physics.particle.STOKES_RE_MAX` a note on stderr says that Stokes drag
does not hold there) and ``gains``: for each axis (``x``, ``y``) and
gain (``kp, ki, kd``: linear/adapted; ``kp_eff, ki_eff, kd_eff``: with the Eq 24 τ terms)
its ``initial, final, min, max`` in loop units (as in the gain files). ``--trace FILE.csv``
writes the run per frame: time, true/measured position and reference (m), the four coil
currents (A) and the gains (loop units); the line ``trace: FILE`` on stderr says where.

``outcome`` is ``reached``, ``not_reached``, ``collided``, or, for a run the simulator
stopped (:mod:`magcarrier.control.run_limits`), ``left_reservoir``, ``non_finite`` or
``runaway``; ``message`` says what happened. Exit code 0 when reached without collision,
1 not reached or collided, 2 on bad input (including a run over ``--max-duration`` /
``--max-memory-mb``, refused before it starts, and sizes outside the bounds of
:mod:`magcarrier.control.run_limits`: speed, settle time, durations, seed), 3 for a
stopped run. ``SCENE`` is a file or the name of a shipped scene
(:func:`magcarrier.planning.scene.find_scene`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path

from magcarrier.cli import CommandError
from magcarrier.cli.common import load_scene, non_negative_int, one_line
from magcarrier.cli.paths import CSV, check_output_file, prepare_parent, report_written
from magcarrier.control.allocation import I_MAX
from magcarrier.control.run_limits import MAX_SEED
from magcarrier.exceptions import StokesWarning

MAX_DIAMETER_UM = 2000.0
"""Largest ``--diameter-um``: a 2 mm sphere, a fifth of the reservoir's side."""
MAX_I_MAX = 10.0
"""Largest ``--i-max``, A: five times the drivers' limit (:data:`~magcarrier.control.allocation.I_MAX`)."""

__all__ = ["handler", "register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` sub-command to ``subparsers``."""
    ap = subparsers.add_parser(
        "simulate",
        help="closed-loop simulation of a planned path (PID / NPID / A-NPID)",
        description=__doc__.split("\n\n")[0],
    )
    ap.add_argument(
        "--scene", type=Path, required=True, help="scene TOML file or a shipped scene's name"
    )
    ap.add_argument(
        "--controller",
        choices=("pid", "npid", "anpid", "mpc"),
        default="anpid",
        help="controller: PID, non-linear PID or adaptive NPID (paper Eq 23-34), or MPC "
        "(magcarrier.control.mpc, its defaults: no --gains)",
    )
    ap.add_argument(
        "--planner",
        choices=("apf", "fmm", "grid"),
        default="apf",
        help="path planner (magcarrier.planning.planners)",
    )
    ap.add_argument(
        "--speed", type=float, required=True, metavar="M_PER_S", help="average speed, m/s"
    )
    ap.add_argument("--gains", type=Path, default=None, help="gain file (JSON, loop units)")
    ap.add_argument(
        "--model",
        choices=("paper", "full"),
        default="paper",
        help="plant: the paper's constant-b model or the full coil-array field map",
    )
    ap.add_argument(
        "--meniscus",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="wall meniscus force",
    )
    ap.add_argument("--noise-um", type=float, default=1.0, help="measurement noise σ, µm")
    ap.add_argument(
        "--diameter-um",
        type=float,
        default=100.0,
        metavar="UM",
        help="particle diameter, µm (the plant's and the controller model's; the path keeps "
        "the scene's clearance, collisions are judged with this particle's radius)",
    )
    ap.add_argument(
        "--fps", type=float, default=30.0, help="camera and controller rate, frames/s (1-1000)"
    )
    ap.add_argument(
        "--latency-frames",
        type=non_negative_int("--latency-frames", 10),
        default=1,
        metavar="N",
        help="camera latency, frames (0-10)",
    )
    ap.add_argument(
        "--i-max",
        type=float,
        default=I_MAX,
        metavar="A",
        help=f"coil current limit, A (default {I_MAX:g}, the drivers'; at most {MAX_I_MAX:g})",
    )
    ap.add_argument("--settle", type=float, default=3.0, help="time held at the goal, s")
    ap.add_argument(
        "--seed",
        type=non_negative_int("--seed", MAX_SEED),
        default=0,
        help="seed of the measurement noise (integer >= 0; this command runs without Brownian motion)",
    )
    ap.add_argument(
        "--max-duration",
        type=float,
        default=None,
        metavar="S",
        help="refuse runs longer than this simulated time, s (reference + settling; "
        "default: magcarrier.control.run_limits.RunLimits's, stated in the refusal)",
    )
    ap.add_argument(
        "--max-memory-mb",
        type=float,
        default=None,
        metavar="MIB",
        help="refuse runs whose logs would take more memory than this, MiB (default: "
        "RunLimits's, stated in the refusal)",
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument(
        "--trace",
        type=Path,
        default=None,
        metavar="FILE.csv",
        help="write the per-frame trajectory, reference, currents and gains (loop units) as CSV",
    )
    ap.set_defaults(func=handler)


def _gains(controller: str, path: Path | None) -> dict:
    """The chosen controller's loop-unit gains from ``--gains`` (or the shipped default)."""
    from magcarrier.control.gains import GAINS_DIR, KINDS, load_gains
    from magcarrier.exceptions import GainFileError

    if path is None:
        name = "anpid" if controller == "npid" else controller
        path = GAINS_DIR / f"{name}_tuned.json"
    if path.is_dir():
        raise CommandError(f"--gains {path}: is a folder, expected a JSON gain file", 2)
    if not path.is_file():
        raise CommandError(f"gain file not found: {path}", 2)
    data = path.read_bytes()
    if b"\x00" in data:
        raise CommandError(f"--gains {path}: binary data, expected a JSON gain file (text)", 2)
    if data.startswith(b"\xef\xbb\xbf"):
        raise CommandError(
            f"--gains {path}: starts with a byte-order mark; save it as UTF-8 without BOM", 2
        )
    try:
        _, gains = load_gains(path)
    except GainFileError as err:  # names the file, the field and the value as written
        raise CommandError(f"--gains {one_line(err)}", 2) from None
    allowed = set(KINDS[controller].__dataclass_fields__)
    return {k: v for k, v in gains.items() if k in allowed}


def _check_sizes(args: argparse.Namespace) -> None:
    """Every size of the run within the bounds of :mod:`magcarrier.control.run_limits`
    (the same as ``rig run``'s and a sweep spec's), before any work."""
    from magcarrier.control.run_limits import check_duration, check_speed
    from magcarrier.validation import ParameterError

    try:  # (the seed is bounded by its parser type)
        check_speed("--speed", args.speed)
        check_duration("--settle", args.settle, allow_zero=True)
        if args.max_duration is not None:
            check_duration("--max-duration", args.max_duration)
    except ParameterError as err:
        raise CommandError(one_line(err), 2) from None
    if not (math.isfinite(args.noise_um) and args.noise_um >= 0):
        raise CommandError(f"--noise-um = {args.noise_um!r}: must be finite and >= 0", 2)
    if not (math.isfinite(args.diameter_um) and 0 < args.diameter_um <= MAX_DIAMETER_UM):
        raise CommandError(
            f"--diameter-um = {args.diameter_um!r}: must be in (0, {MAX_DIAMETER_UM:g}] µm "
            "(a sphere in the 10 mm reservoir)",
            2,
        )
    if not (math.isfinite(args.fps) and 1 <= args.fps <= 1000):
        raise CommandError(f"--fps = {args.fps!r}: must be in [1, 1000] frames/s", 2)
    if not (math.isfinite(args.i_max) and 0 < args.i_max <= MAX_I_MAX):
        raise CommandError(f"--i-max = {args.i_max!r}: must be in (0, {MAX_I_MAX:g}] A", 2)
    v = args.max_memory_mb
    if v is not None and not (v > 0 and math.isfinite(v)):
        raise CommandError(f"--max-memory-mb = {v!r}: must be finite and > 0", 2)


def handler(args: argparse.Namespace) -> int:
    """Run the ``simulate`` sub-command; return the exit code."""
    from magcarrier.control.disturbances import Disturbances, Meniscus, Sampling
    from magcarrier.control.gains import controller_from_gains
    from magcarrier.control.run_limits import RunLimits
    from magcarrier.control.simulator import System, simulate
    from magcarrier.physics.particle import STOKES_RE_MAX, Particle
    from magcarrier.planning.planners import plan
    from magcarrier.planning.trajectory import Trajectory

    _check_sizes(args)
    trace_path = getattr(args, "trace", None)
    if trace_path is not None:
        trace_path = check_output_file("--trace", trace_path, CSV)
    if args.controller == "mpc" and args.gains is not None:
        raise CommandError(
            f"--gains {args.gains}: the MPC takes no gain file (it runs on the defaults of "
            "magcarrier.control.mpc)",
            2,
        )
    gains = None if args.controller == "mpc" else _gains(args.controller, args.gains)
    scene = load_scene(args.scene)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        planned = plan(scene, getattr(args, "planner", "apf"))
    if planned.status != "reached":
        raise CommandError(
            f"scene {scene.name!r} has no path: the planner stopped with {planned.status!r}", 1
        )
    if planned.path.shape[0] < 2:  # start = goal: reached before a step, no path to follow
        raise CommandError(
            f"scene {scene.name!r}: its start and goal coincide, so there is no path to track", 2
        )
    traj = Trajectory.from_path(planned.path, speed=args.speed)
    particle = Particle(diameter=args.diameter_um / 1e6)  # µm → m, 100 µm exactly 1e-4 m
    system = System.build(args.model, particle=particle, i_max=args.i_max)
    sampling = Sampling(fps=args.fps, latency_frames=args.latency_frames)
    if args.controller == "mpc":
        from magcarrier.control.mpc import MPC

        # offline: no wall-clock limit
        ctrl = MPC.for_system(system, sampling, time_limit=math.inf)
    else:
        ctrl = controller_from_gains(args.controller, gains, system)
    dist = Disturbances(
        meniscus=Meniscus() if args.meniscus else None, noise_std=args.noise_um * 1e-6
    )
    limits = RunLimits(
        **({} if args.max_duration is None else {"max_duration_s": args.max_duration}),
        **({} if args.max_memory_mb is None else {"max_memory_bytes": args.max_memory_mb * 2**20}),
    )
    with warnings.catch_warnings():  # said below, once, with the run's number
        warnings.simplefilter("ignore", StokesWarning)
        res = simulate(
            traj,
            ctrl,
            system,
            sampling=sampling,
            disturbances=dist,
            seed=args.seed,
            settle_time=args.settle,
            limits=limits,
        )
    summary = res.metrics(scene).summary(0)
    outcome, message, code = _outcome(res.info, summary)
    if summary["reynolds_max"] > STOKES_RE_MAX:
        # a stopped run's last step is not logged: its peak is a lower bound
        least = "at least " if code == 3 else ""
        print(
            f"magcarrier simulate: note: the particle's Reynolds number (Eq 11) reached "
            f"{least}{summary['reynolds_max']:.3g}, beyond Stokes drag's range "
            f"(≤ {STOKES_RE_MAX:g}): this run rests on a drag model outside its range",
            file=sys.stderr,
        )
    summary = {**summary, "outcome": outcome, "message": message}
    if trace_path is not None:
        created = prepare_parent(trace_path)
        report_written("trace", _write_trace(trace_path, res, system.output_scale), created)
    if args.json and res.gains:
        summary["gains"] = _gains_summary(res, system.output_scale)
    if args.json:
        print(json.dumps({k: _json_value(v) for k, v in summary.items()}, allow_nan=False))
    else:
        print(f"scene {scene.name}, {args.controller}, {args.model} model, {args.speed:g} m/s")
        for key, value in summary.items():
            print(f"  {key}: {value:.6g}" if isinstance(value, float) else f"  {key}: {value}")
        if code:
            print(f"magcarrier simulate: {message}", file=sys.stderr)
    return code


_GAIN_NAMES = ("kp", "ki", "kd", "kp_eff", "ki_eff", "kd_eff")


def _gains_summary(res: object, scale: float) -> dict:
    """``{axis: {gain: {initial, final, min, max}}}`` of run 0, loop units (gain / ``scale``).

    ``kp, ki, kd`` are the linear (for A-NPID: adapted) gains, ``*_eff`` those applied
    (with the Eq 24 τ terms); non-finite values become None.
    """
    import numpy as np

    out: dict = {}
    for k, axis in enumerate("xy"):
        out[axis] = {}
        for name in _GAIN_NAMES:
            if name not in res.gains:  # type: ignore[attr-defined]
                continue
            g = res.gains[name][:, 0, k] / scale  # type: ignore[attr-defined]
            finite = g[np.isfinite(g)] if np.isfinite(g).any() else g
            out[axis][name] = {
                key: _json_value(float(v))
                for key, v in (
                    ("initial", g[0]),
                    ("final", g[-1]),
                    ("min", finite.min()),
                    ("max", finite.max()),
                )
            }
    return out


def _write_trace(path: Path, res: object, scale: float) -> Path:
    """Write run 0 per frame: ``t_s``, true and measured position and reference (m), the
    four coil currents (A) and every logged gain per axis (loop units)."""
    from magcarrier.artifacts import save_table

    cols = {"t_s": res.t}  # type: ignore[attr-defined]
    for k, axis in enumerate("xy"):
        cols[f"{axis}_m"] = res.pos[:, 0, k]  # type: ignore[attr-defined]
        cols[f"{axis}_meas_m"] = res.meas[:, 0, k]  # type: ignore[attr-defined]
        cols[f"{axis}_ref_m"] = res.ref[:, 0, k]  # type: ignore[attr-defined]
    for c in range(res.currents.shape[-1]):  # type: ignore[attr-defined]
        cols[f"i{c + 1}_A"] = res.currents[:, 0, c]  # type: ignore[attr-defined]
    for name in _GAIN_NAMES:
        if name in res.gains:  # type: ignore[attr-defined]
            for k, axis in enumerate("xy"):
                cols[f"{name}_{axis}_loop"] = res.gains[name][:, 0, k] / scale  # type: ignore[attr-defined]
    path = Path(path)  # checked to end in .csv (check_output_file): written exactly there
    return save_table(path.parent, path.stem, cols)


def _json_value(v: object) -> object:
    """JSON-ready: numpy scalars to Python, non-finite floats to None."""
    if hasattr(v, "item"):
        v = v.item()  # type: ignore[union-attr]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _outcome(info: dict, summary: dict) -> tuple[str, str, int]:
    """``(outcome, message, exit code)`` of the single run (see the module docstring)."""
    stop = str(info.get("outcome", ["ok"])[0])
    if stop != "ok":
        return stop, str(info["stop_message"][0]), 3
    if summary["collided"]:
        return "collided", "the particle touched an obstacle or a channel edge", 1
    if summary["reached"]:
        return "reached", "goal reached without collision", 0
    return (
        "not_reached",
        f"the particle did not settle at the goal (steady-state error {summary['sse_um']:.3g} µm)",
        1,
    )
