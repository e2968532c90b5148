"""``magcarrier adapt [--write FILE] [--write-gains DIR] [--recompute] [--quick]``: the
adaptation study.

Obtains :func:`magcarrier.experiments.adaptation.obtain`'s result (the full study, or its
quick configuration with ``--quick``) and prints where it came from and each rule's chosen
``γ_1, γ_2, γ_3`` and failure onsets. The shipped record ``data/studies/adaptation.json``
is read back when it is of the parameters asked for and the code still reproduces it
(seconds); otherwise, with ``--recompute`` and with ``--write``, the sweep is run here
(about a minute). ``--write FILE`` saves the sweep's per-run outcomes as the study's record
(:func:`magcarrier.experiments.adaptation.to_record`), which the notebook reads instead of
running the sweep: ``magcarrier adapt --write data/studies/adaptation.json``.
``--write-gains DIR`` writes the chosen sets as ``DIR/anpid_adapted_<rule>.json`` (the hand
gains with the chosen γ, the onsets as ``boundary``), which
:mod:`magcarrier.experiments.ablation` reads. Also runs as ``python -m
magcarrier.cli.adapt``. Exit code 0.
"""

from __future__ import annotations

import argparse

from magcarrier.cli.common import add_subcommand

__all__ = ["handler", "main", "register"]


def _arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "--write",
        type=str,
        default=None,
        metavar="FILE",
        help="save the sweep as the study's record FILE (data/studies/adaptation.json)",
    )
    ap.add_argument(
        "--write-gains",
        type=str,
        default=None,
        metavar="DIR",
        help="write the chosen sets as DIR/anpid_adapted_<rule>.json (default: print only)",
    )
    ap.add_argument(
        "--recompute",
        action="store_true",
        help="run the sweep here even when the saved record applies (--write implies it)",
    )
    ap.add_argument(
        "--quick", action="store_true", help="the quick configuration (seconds; for a check)"
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``adapt`` sub-command to ``subparsers``."""
    add_subcommand(
        subparsers,
        "adapt",
        "adaptation study: save its sweep, choose the A-NPID's γ and write them as gain files",
        __doc__.split("\n\n")[0],
        _arguments,
        handler,
    )


def handler(args: argparse.Namespace) -> int:
    """Obtain the study (run it with ``--recompute`` or ``--write``); print (and with
    ``--write`` / ``--write-gains`` write) its results; 0."""
    import time
    from pathlib import Path

    import numpy as np

    from magcarrier.analysis import records
    from magcarrier.control.gains import save_gains
    from magcarrier.experiments import adaptation
    from magcarrier.reporting.sections.adaptation import gain_note

    p = adaptation.Params.of(args.quick)
    t0 = time.perf_counter()
    # a record saved with --write is of a sweep run here, with its run time
    res = adaptation.obtain(p, recompute=args.recompute or args.write is not None)
    wall = time.perf_counter() - t0
    print(f"{res.source} ({wall:.1f} s)")
    for rule in adaptation.RULES:
        onset = {g: res.boundary["onset"][rule, g] for g in res.chosen[rule]}
        print(rule, res.chosen[rule], onset)
        if args.write_gains:
            save_gains(
                f"{args.write_gains}/anpid_adapted_{rule}.json",
                "anpid",
                {**adaptation.base_gains(rule), **res.chosen[rule]},
                source="magcarrier.experiments.adaptation (chosen γ)",
                note=gain_note(rule, res.params),
                # JSON has no inf: a boundary outside the swept range is written as null
                boundary={g: (b if np.isfinite(b) else None) for g, b in onset.items()},
            )
    if args.write:
        Path(args.write).parent.mkdir(parents=True, exist_ok=True)
        path = records.write(args.write, adaptation.to_record(res, wall_time_s=round(wall, 1)))
        print(f"sweep of {res.sweep['seed'].size} runs ({wall:.0f} s) -> {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m magcarrier.cli.adapt``: the ``adapt`` sub-command on its own.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv[1:]``).
    """
    from magcarrier.cli import plain

    ap = argparse.ArgumentParser(
        prog="python -m magcarrier.cli.adapt", description=plain(__doc__.split("\n\n")[0])
    )
    _arguments(ap)
    return handler(ap.parse_args(argv))


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
