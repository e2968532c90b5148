"""``magcarrier plan SCENE [--planner {apf,fmm,grid}] [--json] [--plot out.png]``: plan a path.

The planners (:func:`magcarrier.planning.planners.plan`): ``apf``, the paper's artificial
potential field (Eq 15-22, the default), ``fmm``, fast marching, and ``grid``, Dijkstra on
a grid with clearance. Prints the status, number of points, path length (mm) and minimum
clearance (µm); with ``--json`` one JSON object instead (SI units: metres, seconds) holding
those fields and the path as a list of ``[x, y]`` in metres. The exit code is 0 when the
goal was reached, 1 otherwise, 2 on a bad scene file or argument. ``--plot`` writes a
figure (``.png``, ``.pdf`` or ``.svg``; a folder there is an error) and says where on
stderr. ``SCENE`` is a file, or the name of a shipped scene (``paper``, ``straight``,
``blocked``) looked up by :func:`magcarrier.planning.scene.scene_path`
(``$MAGCARRIER_SCENES``, then ``data/scenes``).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from magcarrier.cli.common import load_scene, non_negative_int
from magcarrier.cli.paths import PLOT, check_output_file, prepare_parent, report_written
from magcarrier.control.run_limits import MAX_SEED
from magcarrier.exceptions import CommandError

__all__ = ["handler", "register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``plan`` sub-command to ``subparsers``."""
    ap = subparsers.add_parser(
        "plan",
        help="plan a collision-free path through a scene (APF of paper Eq 15-22, FMM or grid)",
        description=__doc__.split("\n\n")[0],
    )
    ap.add_argument(
        "scene", type=Path, help="scene TOML file (e.g. data/scenes/paper.toml) or a scene name"
    )
    ap.add_argument("--json", action="store_true", help="print one JSON object (SI units)")
    ap.add_argument(
        "--planner",
        choices=("apf", "fmm", "grid"),
        default="apf",
        help="apf: potential field (paper); fmm: fast marching; grid: Dijkstra with clearance",
    )
    ap.add_argument("--plot", type=Path, metavar="OUT.png", help="save a plot of the path")
    ap.add_argument(
        "--escape",
        choices=("wall_follow", "random_walk", "none"),
        default=None,
        help="local-minimum escape strategy (default: the planner's)",
    )
    ap.add_argument(
        "--seed",
        type=non_negative_int("--seed", MAX_SEED),
        default=None,
        help="seed of the escape strategy, integer >= 0 (default: the planner's)",
    )
    ap.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    """Run the ``plan`` sub-command; return the exit code (0 reached, 1 not reached)."""
    from dataclasses import replace

    from magcarrier.planning.apf import APFParams
    from magcarrier.planning.planners import plan

    planner = getattr(args, "planner", "apf")
    for flag, value in (("--escape", args.escape), ("--seed", args.seed)):
        if planner != "apf" and value is not None:
            raise CommandError(f"{flag} {value}: applies to --planner apf only, not {planner}")
    if args.plot is not None:
        check_output_file("--plot", args.plot, PLOT)
    scene = load_scene(args.scene)  # a bad file: ValueError, one line and exit 2 (cli.main)
    params = APFParams() if planner == "apf" else None
    if params is not None and args.escape is not None:
        params = replace(params, escape=args.escape)
    if params is not None and args.seed is not None:
        params = replace(params, seed=args.seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # reported below, once, in the output
        result = plan(scene, planner, params)
    if args.plot is not None:
        import matplotlib.pyplot as plt

        from magcarrier.artifacts import DPI
        from magcarrier.plotting.scene import draw_scene

        fig, ax = plt.subplots(figsize=(5, 5))
        draw_scene(ax, scene, result.path)
        created = prepare_parent(args.plot)
        fig.savefig(args.plot, dpi=DPI, bbox_inches="tight")
        plt.close(fig)
        report_written("figure", args.plot, created)
    if args.json:
        out = {"scene": scene.name, **result.to_dict()}
        print(json.dumps(out, allow_nan=False))
    else:
        print(f"scene: {scene.name}")
        print(f"planner: {planner}")
        print(f"status: {result.status}")
        print(f"points: {result.path.shape[0]}")
        print(f"length: {result.length * 1e3:.4f} mm")
        print(f"min clearance: {result.min_clearance * 1e6:.2f} µm")
        print(f"iterations: {result.iterations}  escapes: {len(result.escapes)}")
        print(f"planning time: {result.wall_time_s * 1e3:.2f} ms")
        if result.message and not result.reached:
            print(f"message: {result.message}")
        for w in result.warnings:
            print(f"warning: {w}", file=sys.stderr)
    return 0 if result.reached else 1
