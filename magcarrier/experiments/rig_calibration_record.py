"""The calibration study's saved record: its results as JSON, and back.

The full study (:mod:`magcarrier.experiments.rig_calibration`: 20 trials and 3 × 20
closed-loop runs, run ``s`` on trial ``s``'s plant) takes longer than a notebook's budget,
so ``make bench`` saves its per-trial and per-draw results as a record (:func:`to_record`, in
:data:`BENCH_RESULTS`) and the notebook rebuilds the result from it (:func:`obtain`,
:func:`from_record`). This module is the study's mapping (which fields, which arms) on
:mod:`magcarrier.analysis.records` (versioned JSON, refused when of another version,
other parameters, or missing a field or an arm). :func:`obtain`, the notebook's entry
point, is also reached as ``rig_calibration.obtain`` (resolved on first access: this
module imports the study).

The on-disk layout (:data:`RECORD_VERSION`) is what existing files hold: changing it
means a new version, and the old records are then refused and the study is run again.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from magcarrier.analysis import records
from magcarrier.exceptions import RecordError
from magcarrier.experiments import rig_calibration as rc

__all__ = [
    "BENCH_RECORD_AT",
    "BENCH_RESULTS",
    "RECORD_VERSION",
    "bench_record",
    "from_record",
    "obtain",
    "params_record",
    "record_problem",
    "to_record",
]

RECORD_VERSION = 3
"""Version of :func:`to_record`'s layout (2: the closed loop has the oracle arm; 3: the
closed-loop runs are on the trials' plants, run ``s`` on trial ``s``'s plant with noise
seed ``s``, said by ``closed_loop_plants``). A record of an older version (version 2: every
run on one fixed plant) is refused and the study is run again."""

BENCH_RESULTS = "figures/bench/results.json"
"""Where ``make bench`` saves its results (relative to the source checkout)."""

BENCH_RECORD_AT = ("benchmarks", "calibration", "record")
"""Keys of the study's record inside :data:`BENCH_RESULTS`."""

_TRIAL_KEYS = ("true", "fitted", "se", "true_latency", "fitted_latency", "rig_time_s", "verdicts")
_CLOSED_LOOP_KEYS = ("ise_mm2s", "sse_um", "outcomes")
_PLANT_KEYS = ("trial", "seed")


def params_record(params: rc.Params) -> dict[str, Any]:
    """``params`` as JSON-able values (what a record is checked against).

    Parameters
    ----------
    params : magcarrier.experiments.rig_calibration.Params

    Returns
    -------
    dict
        Every field of ``params`` but ``board`` (a record's numbers do not depend on
        the simulated board), tuples as lists and the protocol as
        :meth:`~magcarrier.rig.calibration.calibration_protocol.CalibrationProtocol.to_dict`.
    """
    return {
        "n_trials": params.n_trials,
        "n_seeds": params.n_seeds,
        "seed": params.seed,
        "factor_range": list(params.factor_range),
        "max_latency": params.max_latency,
        "drift_speed": params.drift_speed,
        "protocol": params.protocol.to_dict(),
        "speed": params.speed,
        "tolerance": params.tolerance,
    }


def to_record(result: rc.Result, **extra: Any) -> dict[str, Any]:
    """The per-trial and per-seed results as JSON-able lists (what the benchmark saves in
    ``results.json`` for the notebook, :func:`from_record`; a file of its own is written
    with :func:`magcarrier.analysis.records.write`).

    Parameters
    ----------
    result : magcarrier.experiments.rig_calibration.Result
    **extra
        JSON-able values stored at the record's top level too (e.g. ``saved_by``, shown
        in :func:`from_record`'s ``source``; the benchmark's ``wall_s``).

    Returns
    -------
    dict
        ``version`` (:data:`RECORD_VERSION`), ``params`` (:func:`params_record`),
        ``board``, ``trials`` (``true``, ``fitted``, ``se``: n_trials lists of 4;
        ``true_latency``, ``fitted_latency``: frames; ``rig_time_s``; ``verdicts``) and
        ``closed_loop`` (``ise_mm2s``, ``sse_um``, ``outcomes``: per arm of the result,
        n_seeds values), ``closed_loop_plants`` (``trial``: the trial whose plant and
        fitted calibration each closed-loop run used, ``seed``: its noise seed; n_seeds
        values each, ``s`` and ``s`` for run ``s``), then ``extra``.
    """
    r = result
    return {
        "version": RECORD_VERSION,
        "params": params_record(r.params),
        "board": r.params.board,
        "trials": {
            "true": r.true.tolist(),
            "fitted": r.fitted.tolist(),
            "se": r.se.tolist(),
            "true_latency": r.true_latency.tolist(),
            "fitted_latency": r.fitted_latency.tolist(),
            "rig_time_s": r.rig_time_s.tolist(),
            "verdicts": list(r.verdicts),
        },
        "closed_loop": {
            "ise_mm2s": {k: v.tolist() for k, v in r.ise_mm2s.items()},
            "sse_um": {k: v.tolist() for k, v in r.sse_um.items()},
            "outcomes": {k: list(v) for k, v in r.outcomes.items()},
        },
        "closed_loop_plants": {
            "trial": r.closed_loop_trial.tolist(),
            "seed": list(range(r.closed_loop_trial.size)),
        },
        **extra,
    }


def _layout(params: rc.Params) -> dict[str, Any]:
    """The record layout of a study of ``params`` (:func:`records.problem`'s keywords):
    its version and parameters, ``n_trials`` values of each trial field, ``n_seeds`` of
    each closed-loop metric and outcome in every arm of
    :data:`~magcarrier.experiments.rig_calibration.ARMS` and ``n_seeds`` of each
    closed-loop plant field."""
    return {
        "what": "calibration record",
        "version": RECORD_VERSION,
        "params": params_record(params),
        "series": (
            records.Series("trials", _TRIAL_KEYS, params.n_trials, "n_trials"),
            records.Series("closed_loop", _CLOSED_LOOP_KEYS, params.n_seeds, "n_seeds", rc.ARMS),
            records.Series("closed_loop_plants", _PLANT_KEYS, params.n_seeds, "n_seeds"),
        ),
    }


def record_problem(params: rc.Params, record: Any) -> str | None:
    """Why ``record`` is not a record of this study with ``params`` (one clause:
    version, parameters, a missing trial field, closed-loop arm or plant field, or
    closed-loop runs that are not on the trials' plants), or None.

    Parameters
    ----------
    params : magcarrier.experiments.rig_calibration.Params
        The study's parameters (the board may differ).
    record : object
        A :func:`to_record` dict as read back from JSON.

    Returns
    -------
    str or None
        E.g. ``"calibration record was made with other parameters: n_trials"``.
    """
    found = records.problem(record, **_layout(params))
    if found is not None:
        return found
    # the design: closed-loop run s on trial s's plant and fit, noise seed s
    plants, draws = record["closed_loop_plants"], list(range(params.n_seeds))
    trial, seed = plants.get("trial", []), plants.get("seed", [])  # absent: none, n_seeds = 0
    if trial != draws or seed != draws:
        return (
            "calibration record's closed-loop runs are not on the trials' plants (run s: "
            f"trial s, noise seed s): trial {trial}, seed {seed}"
        )
    return None


def from_record(params: rc.Params, record: dict[str, Any], path: str | None = None) -> rc.Result:
    """The study's result from a saved record, with trial 0 re-run here.

    Trial 0 is calibrated again in this process (its fit is the figure's residual
    example) and compared with the record's trial 0: the result's
    ``record_check`` holds the largest relative difference of the fitted factors and
    whether the latency agrees (a lockstep run is deterministic, so both should match).

    Parameters
    ----------
    params : magcarrier.experiments.rig_calibration.Params
        The study's parameters; the record must have been made with them
        (:func:`params_record`; the board may differ).
    record : dict
        A :func:`to_record` dict (as read back from JSON).
    path : str, optional
        The file the record was read from, as the report and an error should name it
        (``record_path`` of the result; None: not named).

    Returns
    -------
    magcarrier.experiments.rig_calibration.Result
        The record's trials and closed-loop draws (``closed_loop_truth``: each run's
        plant, :func:`~magcarrier.experiments.rig_calibration.draw_truth` of its trial),
        ``example`` = trial 0's re-run fit, ``record_check`` =
        ``{"max_rel_diff": float, "latency_equal": bool}``.

    Raises
    ------
    ValueError
        One line naming ``path`` and :func:`record_problem`'s clause, if the record's
        version or parameters differ from ``params`` (the record is then of another
        study: re-run the benchmark), or a trial field or a closed-loop arm of
        :data:`~magcarrier.experiments.rig_calibration.ARMS` or a closed-loop plant field
        does not hold ``n_trials`` / ``n_seeds`` values, or the closed-loop runs are not
        on the trials' plants.
    """
    found = record_problem(params, record)
    if found is not None:
        raise RecordError(f"{path}: {found}" if path else found)
    tr, cl = record["trials"], record["closed_loop"]
    trial = record["closed_loop_plants"].get("trial", [])
    first = rc.run_trial(params, 0)
    fitted = np.array(tr["fitted"], dtype=float)
    check = {
        "max_rel_diff": float(np.max(np.abs(np.asarray(first["fitted"]) / fitted[0] - 1))),
        "latency_equal": int(first["fitted_latency"]) == int(tr["fitted_latency"][0]),
    }
    return rc.Result(
        params=params,
        true=np.array(tr["true"], dtype=float),
        fitted=fitted,
        se=np.array(tr["se"], dtype=float),
        true_latency=np.array(tr["true_latency"], dtype=np.int64),
        fitted_latency=np.array(tr["fitted_latency"], dtype=np.int64),
        rig_time_s=np.array(tr["rig_time_s"], dtype=float),
        verdicts=list(tr["verdicts"]),
        example=first["fit"],
        ise_mm2s={k: np.array(v, dtype=float) for k, v in cl["ise_mm2s"].items()},
        sse_um={k: np.array(v, dtype=float) for k, v in cl["sse_um"].items()},
        closed_loop_truth=[rc.draw_truth(params, k) for k in trial],
        closed_loop_trial=np.array(trial, dtype=np.int64),
        outcomes={k: list(v) for k, v in cl["outcomes"].items()},
        source=f"saved record ({record.get('saved_by', 'benchmark')})",
        record_check=check,
        record_path=path,
    )


def bench_record(path: str | Path | None = None) -> dict[str, Any] | None:
    """The calibration study's record saved by the benchmark, or None if there is none.

    Parameters
    ----------
    path : path, optional
        A ``results.json`` of ``python -m tests.bench``; default :data:`BENCH_RESULTS`
        in the source checkout (None when the package is installed, not checked out).

    Returns
    -------
    dict or None
        The object at :data:`BENCH_RECORD_AT` (not yet checked: :func:`record_problem`);
        None when the file is missing or not UTF-8 JSON, or holds no record.
    """
    path = records.checkout_path(BENCH_RESULTS) if path is None else path
    return None if path is None else records.read(path, at=BENCH_RECORD_AT)


def obtain(params: rc.Params, record: str | Path | None = "bench", **run_kw: Any) -> rc.Result:
    """The study's result: from the benchmark's saved record when it is of ``params``,
    else run here (:func:`~magcarrier.experiments.rig_calibration.run` with ``run_kw``).

    The full study (20 trials, 3 × 20 closed-loop runs on the trials' plants) takes longer
    than a notebook's budget, so the notebook reads the per-trial and per-draw results ``make bench``
    saved and re-runs trial 0 (:func:`from_record`). The result's ``source`` says which.

    Parameters
    ----------
    params : magcarrier.experiments.rig_calibration.Params
    record : {"bench"} or path or None
        ``"bench"``: :func:`bench_record`'s default file; a path: that ``results.json``;
        None: always run here.
    **run_kw
        Keyword arguments of :func:`~magcarrier.experiments.rig_calibration.run`
        (``scheduler``, ``n_workers``, ``on_task``), used only when the study is run here.

    Returns
    -------
    magcarrier.experiments.rig_calibration.Result
        :func:`from_record`'s (``record_path``: :data:`BENCH_RESULTS` or the given path)
        or ``run``'s; ``source`` says which, and why it was run here
        (:func:`record_problem`'s clause when the record does not apply).
    """
    bench = record == "bench"
    return records.obtain(
        records.checkout_path(BENCH_RESULTS) if bench else record,
        at=BENCH_RECORD_AT,
        skip="asked to run here" if record is None else None,
        problem=lambda rec: record_problem(params, rec),
        load=lambda rec: from_record(params, rec, BENCH_RESULTS if bench else str(record)),
        run=lambda: rc.run(params, **run_kw),
        mark=_with_source,
    )


def _with_source(res: rc.Result, source: str) -> rc.Result:
    # the calibration study's Result is a mutable dataclass: its source is set in place
    res.source = source
    return res
