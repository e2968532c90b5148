"""``magcarrier mpc study|rig``: regenerate the MPC comparison's cached study or its rig runs.

``magcarrier mpc study`` runs the full MPC comparison over plant draws
(:func:`magcarrier.experiments.mpc_comparison.run`, a few minutes) and writes its record
to ``data/studies/mpc.json`` (``--out``), which notebook 14 reads.
``magcarrier mpc rig`` records the seeded simulated-rig runs of the A-NPID and the MPC
(:func:`magcarrier.experiments.mpc_rig.record`) into ``data/rig`` (``--out``); ``--seeds``
and ``--controllers`` choose a subset.
Exit code 0, or 1 when a rig run did not reach its goal.
"""

from __future__ import annotations

import argparse
import sys

from magcarrier.cli.common import add_subcommand

__all__ = ["handler", "register"]


def _arguments(ap: argparse.ArgumentParser) -> None:
    from magcarrier.experiments import mpc_rig

    ap.add_argument("what", choices=("study", "rig"), help="the cached study or the rig runs")
    ap.add_argument(
        "--out",
        default=None,
        metavar="PATH",
        help="study: the record file (default data/studies/mpc.json); rig: the folder of "
        "the runs (default data/rig)",
    )
    ap.add_argument(
        "--n-draws", type=int, default=None, metavar="N", help="study: plant draws (default 20)"
    )
    ap.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=list(mpc_rig.SEEDS),
        metavar="SEED",
        help="rig: the seeds to record (default 0 … 9)",
    )
    ap.add_argument(
        "--controllers",
        nargs="+",
        choices=mpc_rig.CONTROLLERS,
        default=list(mpc_rig.CONTROLLERS),
        help="rig: the controllers to record (default both)",
    )
    ap.add_argument(
        "--board",
        choices=("auto", "simavr", "standin"),
        default="auto",
        help="rig: the simulated board (auto: the real firmware in simavr when built)",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``mpc`` sub-command to ``subparsers``."""
    add_subcommand(
        subparsers,
        "mpc",
        "MPC comparison: regenerate its cached study or its seeded rig runs",
        __doc__.split("\n\n")[0],
        _arguments,
        handler,
    )


def _source_path(*parts: str) -> str:
    from magcarrier.exceptions import CommandError
    from magcarrier.resources import source_root

    root = source_root()
    if root is None:
        raise CommandError("not in a source checkout: give --out")
    return str(root.joinpath(*parts))


def handler(args: argparse.Namespace) -> int:
    """Regenerate what ``args.what`` names; print the files written; return the exit code."""
    from magcarrier.experiments import mpc_comparison, mpc_rig
    from magcarrier.rig.run.dataset import load

    if args.what == "study":
        params = mpc_comparison.Params(
            **({} if args.n_draws is None else {"n_draws": args.n_draws}), rig=False
        )
        out = args.out or _source_path(mpc_comparison.CACHE)
        print(mpc_comparison.save(mpc_comparison.run(params), out))
        return 0
    out = args.out or _source_path("data", "rig")
    code = 0
    for seed in args.seeds:
        for kind in args.controllers:
            path = mpc_rig.record(kind, seed, out, board=args.board)
            print(path)
            if load(path).outcome != "reached":
                print(f"{path.name}: did not reach the goal", file=sys.stderr)
                code = 1
    return code
