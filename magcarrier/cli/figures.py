"""``python -m magcarrier.cli.figures --kernel K --out DIR``: the notebooks and the report.

The command line of :func:`magcarrier.reporting.pipeline.run_all` (``make figures``;
``make notebooks-quick`` adds ``--quick``): every ``notebooks/*.ipynb`` executed with
papermill, in name order, into ``DIR/<notebook>/``, then the report ``DIR/REPORT.md`` and
the claims ledger ``DIR/claims.csv``; a full run into the checkout's ``figures/`` also
rewrites the README's results table from that ledger
(:func:`magcarrier.reporting.readme.update_readme`).
``--quick`` gives the notebooks small parameters (for ``make test``), ``--only`` runs some
of them. Exit code 0, or 1 from a failing cell (the notebook and the cell are named).
``magcarrier figures`` is the same command.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from magcarrier.cli.common import add_subcommand, int_at_least, run_alone
from magcarrier.reporting.pipeline import DEFAULT_TIMEOUT_S, ROOT, run_all
from magcarrier.reporting.readme import update_readme

__all__ = ["add_arguments", "handler", "main", "register"]

_DESCRIPTION = "Execute the notebooks with papermill and build the reproduction report."


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """Add the options (``--kernel``, ``--out``, ``--quick``, ``--only``, ``--timeout``,
    ``--jobs``).

    Parameters
    ----------
    ap : argparse.ArgumentParser
        The parser of ``python -m magcarrier.cli.figures`` or of ``magcarrier figures``.
    """
    ap.add_argument(
        "--kernel", required=True, help="Jupyter kernel name (explicit, as papermill needs)"
    )
    ap.add_argument("--out", type=Path, default=ROOT / "figures", help="output folder for figures")
    ap.add_argument("--quick", action="store_true", help="small parameters (for tests)")
    ap.add_argument("--only", nargs="*", help="notebook stems (or prefixes) to run")
    ap.add_argument("--timeout", type=int, default=DEFAULT_TIMEOUT_S, help="per-cell timeout in s")
    ap.add_argument(
        "--jobs", type=int_at_least("--jobs", 1), default=1,
        help="notebooks executed at once (default 1; make figures and make test use 2)",
    )  # fmt: skip


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``figures`` sub-command to ``subparsers``."""
    add_subcommand(
        subparsers,
        "figures",
        "execute the notebooks (papermill) and build figures/REPORT.md",
        _DESCRIPTION,
        add_arguments,
        handler,
    )


def handler(args: argparse.Namespace) -> int:
    """Run the notebooks and build the report; return the exit code (0; 1 from a failing cell).

    Parameters
    ----------
    args : argparse.Namespace
        ``kernel``, ``out``, ``quick``, ``only``, ``timeout`` and ``jobs``
        (:func:`add_arguments`).
    """
    out = Path(args.out).resolve()  # against the working directory the command started in
    run_all(
        out, kernel=args.kernel, quick=args.quick, only=args.only, timeout_s=args.timeout,
        jobs=args.jobs,
    )  # fmt: skip
    canonical = out == (ROOT / "figures").resolve()
    if canonical and not args.quick and not args.only and (ROOT / "README.md").is_file():
        # the front page's results table comes from the ledger this run wrote
        update_readme(ROOT / "README.md", out / "claims.json")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m magcarrier.cli.figures``; see the module docstring.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).
    """
    return run_alone(
        "python -m magcarrier.cli.figures", add_arguments, handler, argv, description=_DESCRIPTION
    )


if __name__ == "__main__":
    raise SystemExit(main())
