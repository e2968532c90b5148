"""``magcarrier sweep SPEC --out DIR``: a Monte-Carlo robustness sweep on dask.

Runs the spec (:mod:`magcarrier.sweep.spec`; a TOML file, or the name of a shipped spec:
``quick``, ``small``, ``example``, from ``data/sweeps`` or the installed package's copy)
in chunks on a ``dask.distributed`` LocalCluster sized to the machine, or on a running
scheduler with ``--scheduler ADDRESS`` (start one with ``dask scheduler`` and workers
with ``dask worker ADDRESS``), with a progress bar (chunks done, ETA). Writes
``DIR/runs.parquet`` (one row per run), ``DIR/runs.dictionary.json``,
``DIR/summary.csv`` and the figures ``DIR/robustness_*.png``. Run again with the same spec
to resume an interrupted sweep (only missing chunks are computed); a changed spec in
the same DIR is refused, naming what changed, and so is a chunk from another sweep, a
second sweep on a DIR in use (naming the holder) and more ``--workers`` than
:func:`magcarrier.sweep.cluster.max_workers` (4 per CPU). The spec, its files and its
sizes are checked before any chunk runs. Exit code 0 on success, 2 on bad input or a
refused DIR.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from magcarrier.cli import CommandError
from magcarrier.cli.common import one_line
from magcarrier.cli.paths import check_output_folder

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["handler", "register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sweep`` sub-command to ``subparsers``."""
    ap = subparsers.add_parser(
        "sweep",
        help="Monte-Carlo robustness sweep from a TOML spec (dask)",
        description=__doc__.split("\n\n")[0].replace("``", ""),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ap.add_argument(
        "spec",
        help="sweep spec TOML file (e.g. data/sweeps/example.toml) or a shipped name (quick)",
    )
    ap.add_argument("--out", type=Path, required=True, help="output folder (resumed if it exists)")
    ap.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="dask scheduler address (tcp://host:8786); default: a LocalCluster; "
        "'serial': no dask, in this process",
    )
    ap.add_argument(
        "--workers",
        type=int,
        default=None,
        help="LocalCluster workers, at most 4 per CPU (default: CPU count)",
    )
    ap.add_argument(
        "--no-figures", action="store_true", help="write the tables only, not the figures"
    )
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    """Run the ``sweep`` sub-command; return the exit code."""
    from magcarrier.sweep import SweepError, load_spec, run_sweep
    from magcarrier.sweep.cluster import SERIAL, check_workers
    from magcarrier.sweep.spec import find_spec
    from magcarrier.validation import ParameterError

    if args.out.exists() and not args.out.is_dir():
        raise CommandError(f"--out {args.out}: exists and is not a folder", 2)
    check_output_folder("--out", args.out)
    try:
        if args.workers is not None:
            check_workers("--workers", args.workers)
    except ParameterError as err:
        raise CommandError(one_line(err), 2) from None
    if args.workers is not None and args.scheduler is not None:
        where = "in this process" if args.scheduler == SERIAL else f"on {args.scheduler}"
        raise CommandError(
            f"--workers sizes the local cluster; with --scheduler {args.scheduler} the sweep "
            f"runs {where} (start the workers there)",
            2,
        )
    given = Path(args.spec)
    # a bare name is a shipped spec; a path is only ever that file (never a shipped one)
    named = not given.exists() and not given.suffix and len(given.parts) == 1
    try:
        spec = load_spec(find_spec(args.spec) if named else given)
        res = run_sweep(
            spec,
            args.out,
            scheduler=args.scheduler,
            n_workers=args.workers,
            progress=not args.quiet,
        )
    except (SweepError, ParameterError) as err:
        raise CommandError(one_line(err), 2) from None
    if not args.no_figures:
        from magcarrier.reporting.sections.robustness import save_sweep_figures

        save_sweep_figures(res.table, args.out)
    print(
        f"sweep {spec.name}: {len(res.table)} runs in {res.wall_s:.1f} s "
        f"({res.computed_chunks} chunks computed, {res.reused_chunks} reused) -> {args.out}"
    )
    outside = _outside_stokes(res.table)
    if outside:
        print(f"magcarrier sweep: note: {outside}", file=sys.stderr)
    return 0


def _outside_stokes(table: pd.DataFrame) -> str:
    """What the run table says of runs beyond Stokes drag's range ("" when none, or when
    the table has no ``reynolds_max`` column)."""
    from magcarrier.physics.particle import STOKES_RE_MAX
    from magcarrier.sweep.summary import stokes_range

    st = stokes_range(table)
    if st is None or st.over == 0:
        return ""
    return (
        f"{st.over} of {st.runs} runs reach a particle Reynolds number above "
        f"{STOKES_RE_MAX:g} (up to {st.peak:.3g}; {st.over_stopped} of them stopped by the "
        "run monitor), where Stokes drag, the plant's, does not hold: their rows rest on a "
        "drag model outside its range (column reynolds_max)"
    )
