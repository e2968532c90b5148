"""``magcarrier simulate``: plan a scene, track the path in closed loop, print the metrics.

``magcarrier simulate --scene SCENE.toml --controller {pid,npid,anpid} --speed M_PER_S
[--gains FILE] [--model {paper,full}] [--meniscus/--no-meniscus] [--seed N] [--json]``

The path is planned with APF (:func:`magcarrier.planning.apf.plan`), timed at the average
speed (m/s), and tracked by the chosen controller at 30 frames/s with one frame of
camera latency. Gains come from a gain file (loop units, see
:mod:`magcarrier.control.tuning`); by default ``data/gains/<controller>_tuned.json`` (NPID: the
A-NPID file's non-adaptive part). A file for another controller kind contributes the
parameters the chosen controller has. With ``--json`` one JSON object is printed with
``ise_x_mm2s, ise_y_mm2s, sse_um, max_dev_um, reached, collided, duration_s``.
Exit code 0 when the goal is reached without collision, 1 otherwise, 2 on bad input.
``SCENE`` is a file or the name of a shipped scene (:func:`magcarrier.planning.scene.find_scene`).
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

from magcarrier.cli import CommandError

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
    ap.add_argument("--controller", choices=("pid", "npid", "anpid"), default="anpid")
    ap.add_argument(
        "--speed", type=float, required=True, metavar="M_PER_S", help="average speed, m/s"
    )
    ap.add_argument("--gains", type=Path, default=None, help="gain file (JSON, loop units)")
    ap.add_argument("--model", choices=("paper", "full"), default="paper")
    ap.add_argument(
        "--meniscus",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="wall meniscus force (default on)",
    )
    ap.add_argument("--noise-um", type=float, default=1.0, help="measurement noise σ, µm")
    ap.add_argument("--settle", type=float, default=3.0, help="time held at the goal, s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.set_defaults(func=handler)


def _gains(controller: str, path: Path | None) -> dict:
    from magcarrier.control.tuning import GAINS_DIR, KINDS, load_gains

    if path is None:
        name = "anpid" if controller == "npid" else controller
        path = GAINS_DIR / f"{name}_tuned.json"
    if not path.is_file():
        raise CommandError(f"gain file not found: {path}", 2)
    _, gains = load_gains(path)
    allowed = set(KINDS[controller].__dataclass_fields__)
    return {k: v for k, v in gains.items() if k in allowed}


def handler(args: argparse.Namespace) -> int:
    """Run the ``simulate`` sub-command; return the exit code."""
    from magcarrier.control.disturbances import Disturbances, Meniscus
    from magcarrier.control.simulator import System, simulate
    from magcarrier.control.tuning import controller_from_gains
    from magcarrier.planning.apf import plan
    from magcarrier.planning.scene import Scene, find_scene
    from magcarrier.planning.trajectory import Trajectory

    if not (args.speed > 0 and args.speed < 0.1):
        raise CommandError(f"--speed = {args.speed!r} m/s: must be in (0, 0.1)", 2)
    if not args.noise_um >= 0:
        raise CommandError(f"--noise-um = {args.noise_um!r}: must be >= 0", 2)
    try:
        file = find_scene(args.scene)
    except FileNotFoundError as err:
        raise CommandError(str(err), 2) from None
    scene = Scene.load(file)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        planned = plan(scene)
    if planned.status != "reached":
        raise CommandError(
            f"scene {scene.name!r} has no path: the planner stopped with {planned.status!r}", 1
        )
    traj = Trajectory.from_path(planned.path, speed=args.speed)
    system = System.build(args.model)
    ctrl = controller_from_gains(args.controller, _gains(args.controller, args.gains), system)
    dist = Disturbances(
        meniscus=Meniscus() if args.meniscus else None, noise_std=args.noise_um * 1e-6
    )
    res = simulate(traj, ctrl, system, disturbances=dist, seed=args.seed, settle_time=args.settle)
    summary = res.metrics(scene).summary(0)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"scene {scene.name}, {args.controller}, {args.model} model, {args.speed:g} m/s")
        for key, value in summary.items():
            print(f"  {key}: {value:.6g}" if isinstance(value, float) else f"  {key}: {value}")
    return 0 if summary["reached"] and not summary["collided"] else 1
