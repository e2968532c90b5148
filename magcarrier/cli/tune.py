"""``python -m magcarrier.cli.tune --out data/gains``: re-tune the Fig 8C gains (``make tune``),
or with ``--paper-anpid`` find the paper's three-gain A-NPID.

Without ``--paper-anpid``: tunes the PID and the A-NPID of Fig 8C on the paper scene
(planned path at 1 mm/s, paper model) by differential evolution
(:func:`magcarrier.control.tuning.tune` on :func:`magcarrier.control.tuning.fig8_problem`)
and writes ``<kind>_tuned.json`` for each tuned kind into the output folder
(:func:`magcarrier.control.gains.save_gains`), printing each one's objective.

``--paper-anpid``: searches ``γ_1..3`` and ``w_1..3`` from the hand gains on the Fig 8 path
and the wall test together (:func:`magcarrier.control.tuning.paper_anpid_problem`) and
writes ``anpid_paper.json`` with its provenance (objective, bounds, the bounds the optimum
is at, seed, evaluations, the command). When the optimum leaves ``k_p`` or ``k_d``
effectively fixed (its range over the run below
:data:`magcarrier.analysis.paper_anpid.STILL_PCT` on every test), the search is run again
with that gain forced to move at least
:data:`magcarrier.analysis.paper_anpid.FORCED_PCT` and written as
``anpid_paper_forced_kp.json`` / ``anpid_paper_forced_kd.json``: the adaptation study
reports what the forcing costs. About a minute per search on two cores.

``--quick`` runs 3 generations instead of the default (a smoke test). The same command is
``magcarrier tune``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from magcarrier.cli.common import add_subcommand, run_alone
from magcarrier.resources import data_dir

__all__ = ["add_arguments", "handler", "main", "register"]

_DESCRIPTION = (
    "Re-tune the Fig 8C gains by differential evolution on the paper scene and write them "
    "as gain files (make tune)."
)

_KINDS = ("anpid", "npid", "pid")
"""The kinds of :data:`magcarrier.control.gains.KINDS`, named here so that building the
parser does not import the control layer (the tests check that the two agree)."""

_SCENARIO = "paper scene, planned path, 1 mm/s, paper model, 30 fps, 1 frame latency"
"""The ``scenario`` recorded in each gain file: what
:func:`magcarrier.control.tuning.fig8_problem` simulates."""

PAPER_MAXITER = 100
"""Generations of the ``--paper-anpid`` search (the objective is flat along a γ that does not
move its gain, so the population does not contract and the search ends at this limit)."""

PAPER_POPSIZE = 10
"""Population per parameter of the ``--paper-anpid`` search (10 x 6 = 60 candidates)."""


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """Add the options (``--out``, ``--quick``, ``--maxiter``, ``--seed``, ``--kinds``).

    Parameters
    ----------
    ap : argparse.ArgumentParser
        The parser of ``python -m magcarrier.cli.tune`` or of ``magcarrier tune``.
    """
    ap.add_argument("--out", type=Path, default=data_dir("gains"), help="folder of the gain files")
    ap.add_argument("--quick", action="store_true", help="few generations (smoke test)")
    ap.add_argument(
        "--maxiter",
        type=int,
        default=None,
        help=(
            f"generations of differential evolution (default: 40, {PAPER_MAXITER} with "
            "--paper-anpid, or 3 with --quick)"
        ),
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of the optimiser")
    ap.add_argument(
        "--kinds",
        nargs="*",
        default=["pid", "anpid"],
        choices=_KINDS,
        help="controllers to tune",
    )
    ap.add_argument(
        "--paper-anpid",
        action="store_true",
        help=(
            "find the paper's A-NPID instead: γ1-γ3 and w1-w3 on the Fig 8 path and the wall "
            "test, written as anpid_paper.json (and the forced sets when k_p or k_d stays put)"
        ),
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``tune`` sub-command to ``subparsers``."""
    add_subcommand(
        subparsers,
        "tune",
        "re-tune the Fig 8C gains by differential evolution into gain files",
        _DESCRIPTION,
        add_arguments,
        handler,
    )


def handler(args: argparse.Namespace) -> int:
    """Tune each of ``args.kinds`` and write its gain file; return the exit code (0).

    Parameters
    ----------
    args : argparse.Namespace
        ``out``, ``quick``, ``maxiter``, ``seed``, ``kinds`` and ``paper_anpid``
        (:func:`add_arguments`).
    """
    from magcarrier.control.gains import save_gains
    from magcarrier.control.tuning import fig8_problem, tune

    if args.paper_anpid:
        return _paper_anpid(args)
    maxiter = args.maxiter or (3 if args.quick else 40)
    for kind in args.kinds:
        prob = fig8_problem(kind)
        # DE's population is popsize × parameters: 6 × 9 for the A-NPID, 8 × 3 for the PID
        res = tune(prob, maxiter=maxiter, popsize=6 if kind == "anpid" else 8, seed=args.seed)
        path = save_gains(
            args.out / f"{kind}_tuned.json",
            kind,
            res.gains,
            source="scipy.optimize.differential_evolution",
            scenario=_SCENARIO,
            objective_mm2s=res.cost,
            nfev=res.nfev,
            seed=args.seed,
            maxiter=maxiter,
        )
        print(
            f"{kind}: cost {res.cost:.4g} mm²·s after {res.nfev} runs "
            f"({res.wall_time_s:.1f} s) -> {path}"
        )
    return 0


def _command(args: argparse.Namespace, maxiter: int) -> str:
    """The command that regenerates a ``--paper-anpid`` file, as its provenance quotes it."""
    out = "" if args.out == data_dir("gains") else f" --out {args.out}"
    return f"magcarrier tune --paper-anpid --seed {args.seed} --maxiter {maxiter}{out}"


def _paper_anpid(args: argparse.Namespace) -> int:
    """``--paper-anpid``: the search, its file, and the forced searches it calls for."""
    import numpy as np

    from magcarrier.analysis.paper_anpid import FORCED_GAIN_FILES, FORCED_PCT, STILL_PCT
    from magcarrier.control.gains import save_gains
    from magcarrier.control.tuning import bounds_hit, paper_anpid_problem, tune

    maxiter = args.maxiter or (3 if args.quick else PAPER_MAXITER)
    adapted = {"gamma1": "kp", "gamma2": "ki", "gamma3": "kd"}

    def search(name: str, min_motion: dict[str, float], note: str) -> dict[str, float]:
        prob = paper_anpid_problem(min_motion=min_motion)
        res = tune(prob, maxiter=maxiter, popsize=PAPER_POPSIZE, seed=args.seed)
        runs = prob.runs(res.gains)
        # the largest range over the seeds, per test and gain, %
        motion = {
            t: {k: float(np.max(r.motion[k])) for k in adapted.values()} for t, r in runs.items()
        }
        path = save_gains(
            args.out / name,
            "anpid",
            res.gains,
            source="scipy.optimize.differential_evolution (magcarrier.control.tuning.paper_anpid_problem)",
            note=note,
            objective=prob.describe(),
            objective_value=res.cost,
            space_log10={k: list(v) for k, v in prob.bounds_map.items()},
            at_bound=bounds_hit(prob, res.x),
            motion_pct=motion,
            seed=args.seed,
            maxiter=maxiter,
            popsize=PAPER_POPSIZE,
            nfev=res.nfev,
            nit=res.nit,
            wall_time_s=round(res.wall_time_s, 1),
            command=_command(args, maxiter),
        )  # fmt: skip
        print(f"{name}: objective {res.cost:.4g} after {res.nfev} runs ({res.wall_time_s:.0f} s), "
              f"gain range % {motion} -> {path}")  # fmt: skip
        return {k: max(m[k] for m in motion.values()) for k in adapted.values()}

    moved = search(
        "anpid_paper.json",
        {},
        "the paper's A-NPID (Eq 23-34): γ1-γ3 and w1-w3 found by the optimiser (§2.4), the "
        "initial k_p, k_i, k_d, t_f and T_m held at anpid_hand.json's",
    )
    for gname, fname in FORCED_GAIN_FILES.items():
        k = adapted[gname]
        if moved[k] >= STILL_PCT:  # the optimum adapts it: nothing to force
            continue
        search(
            fname,
            {k: FORCED_PCT},
            f"as anpid_paper.json, with {k} forced to move at least {FORCED_PCT:g} % on every "
            f"test and seed (the unconstrained optimum moves it {moved[k]:.2g} %)",
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m magcarrier.cli.tune --out DIR [--quick] [--maxiter N] [--seed S] [--kinds ...]
    [--paper-anpid]``.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).
    """
    return run_alone(
        "python -m magcarrier.cli.tune",
        add_arguments,
        handler,
        argv,
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


if __name__ == "__main__":
    raise SystemExit(main())
