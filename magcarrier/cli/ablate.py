"""``magcarrier ablate [--write DIR] [--quick]``: run the ablation over plant draws.

Runs :func:`magcarrier.experiments.ablation.run` (the full study, or its quick
configuration with ``--quick``), prints each cell's paired difference from the PID on
every test, and with ``--write DIR`` saves the per-draw results as ``DIR/ablation.json``
(:func:`magcarrier.experiments.ablation.write_cache`), the record the ablation notebook
reads (``magcarrier ablate --write data/studies`` after a change of the study or of the
gain files it reads). Also runs as ``python -m magcarrier.cli.ablate``. Exit code 0.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from magcarrier.cli.common import add_subcommand, run_alone

__all__ = ["add_arguments", "handler", "main", "register"]

_DESCRIPTION = (
    "Run the ablation (PID / NPID / A-PID / A-NPID) over plant draws and save its record."
)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """Add the options (``--write``, ``--quick``).

    Parameters
    ----------
    ap : argparse.ArgumentParser
        The parser of ``python -m magcarrier.cli.ablate`` or of ``magcarrier ablate``.
    """
    ap.add_argument(
        "--write",
        type=Path,
        default=None,
        metavar="DIR",
        help="save the record as DIR/ablation.json (default: print only)",
    )
    ap.add_argument(
        "--quick", action="store_true", help="the quick configuration (seconds; for a check)"
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``ablate`` sub-command to ``subparsers``."""
    add_subcommand(
        subparsers,
        "ablate",
        "ablation over plant draws: paired differences; writes its record",
        _DESCRIPTION,
        add_arguments,
        handler,
    )


def handler(args: argparse.Namespace) -> int:
    """Run the study, print the paired differences from the PID, optionally save; return 0.

    Parameters
    ----------
    args : argparse.Namespace
        ``write`` and ``quick`` (:func:`add_arguments`).
    """
    from magcarrier.experiments import ablation
    from magcarrier.reporting.sections.ablation import verdict

    res = ablation.run(ablation.Params.of(args.quick))
    for (test, a, b), c in res.comparisons.items():
        if b == "PID":
            print(f"{test}: {a} vs PID: {verdict(c, one_plant=not res.params.prior.varies)}")
    if args.write is not None:
        print(f"-> {ablation.write_cache(res, args.write)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m magcarrier.cli.ablate [--write DIR] [--quick]``.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).
    """
    return run_alone(
        "python -m magcarrier.cli.ablate",
        add_arguments,
        handler,
        argv,
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
