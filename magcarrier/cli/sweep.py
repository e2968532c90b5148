"""``magcarrier sweep SPEC.toml --out DIR``: a Monte-Carlo robustness sweep on dask.

Runs the spec (:mod:`magcarrier.sweep.spec`; example: ``data/sweeps/example.toml``)
in chunks on a ``dask.distributed`` LocalCluster sized to the machine, or on a running
scheduler with ``--scheduler ADDRESS`` (start one with ``dask scheduler`` and workers
with ``dask worker ADDRESS``), with a progress bar (chunks done, ETA). Writes
``DIR/runs.parquet`` (one row per run), ``DIR/runs.dictionary.json``,
``DIR/summary.csv`` and the figures ``DIR/robustness_*.png``. Run again with the same spec
to resume an interrupted sweep (only missing chunks are computed); a changed spec in
the same DIR is refused. Exit code 0 on success, 2 on bad input or a refused DIR.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from magcarrier.cli import CommandError

__all__ = ["handler", "register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sweep`` sub-command to ``subparsers``."""
    ap = subparsers.add_parser(
        "sweep",
        help="Monte-Carlo robustness sweep from a TOML spec (dask)",
        description=__doc__.split("\n\n")[0].replace("``", ""),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ap.add_argument("spec", type=Path, help="sweep spec TOML file (e.g. data/sweeps/example.toml)")
    ap.add_argument("--out", type=Path, required=True, help="output folder (resumed if it exists)")
    ap.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="dask scheduler address (tcp://host:8786); default: a LocalCluster; "
        "'serial': no dask, in this process",
    )
    ap.add_argument(
        "--workers", type=int, default=None, help="LocalCluster workers (default: CPU count)"
    )
    ap.add_argument(
        "--no-figures", action="store_true", help="write the tables only, not the figures"
    )
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    """Run the ``sweep`` sub-command; return the exit code."""
    from magcarrier.sweep import SweepError, load_spec, run_sweep
    from magcarrier.validation import ParameterError

    if args.workers is not None and args.workers < 1:
        raise CommandError(f"--workers = {args.workers}: must be >= 1", 2)
    if args.out.exists() and not args.out.is_dir():
        raise CommandError(f"--out {args.out}: exists and is not a folder", 2)
    try:
        spec = load_spec(args.spec)
        res = run_sweep(
            spec,
            args.out,
            scheduler=args.scheduler,
            n_workers=args.workers,
            progress=not args.quiet,
        )
    except (SweepError, ParameterError) as err:
        raise CommandError(str(err), 2) from None
    if not args.no_figures:
        from magcarrier.experiments.robustness import save_sweep_figures

        save_sweep_figures(res.table, args.out)
    print(
        f"sweep {spec.name}: {len(res.table)} runs in {res.wall_s:.1f} s "
        f"({res.computed_chunks} chunks computed, {res.reused_chunks} reused) -> {args.out}"
    )
    return 0
