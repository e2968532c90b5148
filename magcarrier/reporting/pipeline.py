"""Execute the notebooks with papermill and build the reproduction report.

:func:`run_all` runs every ``notebooks/*.ipynb`` in name order (``jobs`` at a time: the
notebooks are independent, each writes only its own folder). Each notebook gets two
parameters besides its own: ``out_dir`` (its folder under the output root, where it writes
PNG, CSV and ``report.json``) and ``quick`` (small sizes, for ``make test``). Executed
copies go to ``build/notebooks/``, never back into ``notebooks/``. A failing cell stops
the run with exit code 1 and names the notebook and the cell. The command line is
``python -m magcarrier.cli.figures --kernel magcarrier --out figures``
(:mod:`magcarrier.cli.figures`; ``make figures``).
"""

from __future__ import annotations

import json
import multiprocessing
import shutil
import sys
import time
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from pathlib import Path

from magcarrier.cores import share_cores
from magcarrier.reporting.report import build_report
from magcarrier.resources import source_root

__all__ = ["DEFAULT_TIMEOUT_S", "ROOT", "run_all", "run_notebook"]

ROOT = source_root() or Path.cwd()
"""The checkout (``notebooks/`` and the default output ``figures/`` are under it), else the
working directory."""
DEFAULT_TIMEOUT_S = 900
"""Per-cell timeout of papermill, s."""


def run_notebook(
    notebook: Path,
    out_dir: Path,
    *,
    kernel: str,
    quick: bool,
    executed_dir: Path,
    timeout_s: int = DEFAULT_TIMEOUT_S,
    extra: dict | None = None,
) -> float:
    """Execute one notebook with papermill; return its wall time in seconds.

    Parameters
    ----------
    notebook : Path
        The stored notebook (without outputs, with a ``parameters`` cell).
    out_dir : Path
        Its output folder, passed as the ``out_dir`` parameter (created; emptied first).
    kernel : str
        Jupyter kernel name.
    quick : bool
        Passed as the ``quick`` parameter (small sizes, for tests).
    executed_dir : Path
        Folder receiving the executed copy (created).
    timeout_s : int
        Per-cell timeout, s.
    extra : dict, optional
        Further notebook parameters.

    Returns
    -------
    float
        Wall time of the execution, s.

    Raises
    ------
    papermill.PapermillExecutionError
        When a cell raises; the exception names the cell.
    """
    import papermill as pm

    if out_dir.is_dir():  # a build output: no file of an earlier run survives beside the new ones
        shutil.rmtree(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    executed_dir.mkdir(parents=True, exist_ok=True)
    params = {"out_dir": str(out_dir.resolve()), "quick": bool(quick), **(extra or {})}
    t0 = time.perf_counter()
    pm.execute_notebook(
        str(notebook),
        str(executed_dir / notebook.name),
        parameters=params,
        kernel_name=kernel,
        execution_timeout=timeout_s,
        cwd=str(notebook.parent),  # as JupyterLab does: notebooks must not depend on the cwd
        progress_bar=False,
        log_output=False,
    )
    return time.perf_counter() - t0


def run_all(
    out: Path,
    *,
    kernel: str,
    quick: bool = False,
    only: list[str] | None = None,
    notebooks_dir: Path = ROOT / "notebooks",
    executed_dir: Path | None = None,
    timeout_s: int = DEFAULT_TIMEOUT_S,
    jobs: int = 1,
) -> dict[str, float]:
    """Execute every notebook (or those whose stem is in ``only``); build the report.

    Parameters
    ----------
    out : Path
        Output root: notebook ``<stem>`` writes into ``out/<stem>``; the report goes to
        ``out/REPORT.md``. A relative path is taken against the working directory of the
        call.
    kernel : str
        Jupyter kernel name.
    quick : bool
        Small parameters.
    only : list of str, optional
        Notebook stems or stem prefixes to run (default: all).
    notebooks_dir : Path
        Folder of the stored notebooks (``_*.ipynb`` are skipped).
    executed_dir : Path, optional
        Folder of the executed copies (default ``build/notebooks``, for a quick run
        ``build/notebooks-quick``, under the checkout: the site renders ``build/notebooks``).
    timeout_s : int
        Per-cell timeout, s.
    jobs : int
        Notebooks executed at once, >= 1. With more than one, each runs from its own process
        (papermill changes its process's working directory) in its own kernel, whose thread
        pools get a ``1/jobs`` share of the cores (:func:`magcarrier.cores.share_cores`);
        ``make figures`` runs 2. The times a notebook reports (planning, detection) are
        then taken beside another notebook.

    Returns
    -------
    dict of str to float
        Wall time per executed notebook stem, s.

    Raises
    ------
    SystemExit
        With code 1 when a cell raises (the notebook and the cell are printed; notebooks
        not yet started are not run).
    ParameterError
        When ``jobs`` is not a positive integer.
    """
    from magcarrier.validation import require_int

    require_int("jobs", jobs, minimum=1)  # before papermill's import
    import papermill as pm

    out = Path(out).resolve()

    books = sorted(p for p in notebooks_dir.glob("*.ipynb") if not p.name.startswith("_"))
    if only:
        books = [b for b in books if b.stem in only or any(b.stem.startswith(o) for o in only)]
    default = ROOT / "build" / ("notebooks-quick" if quick else "notebooks")
    executed = Path(executed_dir).resolve() if executed_dir is not None else default

    def stop(nb: Path, err: BaseException) -> SystemExit:
        """Exit code 1 for a failing cell, after saying where; any other error goes on."""
        if not isinstance(err, pm.PapermillExecutionError):
            raise err
        print(
            f"[magcarrier] FAILED {nb.name}: cell {err.exec_count} raised {err.ename}: {err.evalue}\n"
            f"executed copy with the traceback: {executed / nb.name}",
            file=sys.stderr,
        )
        return SystemExit(1)

    args = {
        "out": out,
        "kernel": kernel,
        "quick": quick,
        "executed": executed,
        "timeout_s": timeout_s,
    }
    times: dict[str, float] = {}
    if jobs == 1:
        for nb in books:
            try:
                times[nb.stem] = _execute(nb, **args)
            except Exception as err:
                raise stop(nb, err) from None
    else:
        # one process per notebook at a time: papermill changes the working directory of its
        # process (os.chdir around each read, write and kernel start), which threads share;
        # the kernels each process starts get their share of the cores for their thread pools
        spawn = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=jobs, mp_context=spawn, initializer=share_cores, initargs=(jobs,)
        ) as pool:
            futures = {pool.submit(_execute, nb, **args): nb for nb in books}
            done, _ = wait(futures, return_when=FIRST_EXCEPTION)
            errors = [f for f in futures if f in done and f.exception() is not None]
            if errors:
                for f in futures:
                    f.cancel()  # those not started; running ones finish
                raise stop(futures[errors[0]], errors[0].exception()) from None
        times = {nb.stem: f.result() for f, nb in futures.items()}
    report = build_report(out, preamble=_preamble(_merge_times(out, times, quick), quick, jobs))
    print(f"[magcarrier] report: {report}")
    return times


def _execute(
    nb: Path, *, out: Path, kernel: str, quick: bool, executed: Path, timeout_s: int
) -> float:
    """:func:`run_notebook` on ``nb`` into ``out/<stem>``, saying when it starts and ends."""
    print(
        f"[magcarrier] executing {nb.name} (kernel {kernel}{', quick' if quick else ''})",
        flush=True,
    )
    t = run_notebook(
        nb, out / nb.stem, kernel=kernel, quick=quick, executed_dir=executed, timeout_s=timeout_s
    )
    print(f"[magcarrier]   {nb.name} done in {t:.1f} s", flush=True)
    return t


def _merge_times(out: Path, times: dict[str, float], quick: bool) -> dict[str, float]:
    """Wall times of this run merged into those kept from earlier runs in ``out``.

    ``--only`` re-runs a few notebooks; the report's preamble still lists every notebook's
    latest time (``out/notebook_times.json``, written atomically). A quick run and a full
    run never mix: the file records which it was.
    """
    from magcarrier.artifacts import write_json_atomic

    file = out / "notebook_times.json"
    kept: dict[str, float] = {}
    if file.is_file():
        try:
            d = json.loads(file.read_text())
            if isinstance(d, dict) and d.get("quick") == quick:
                kept = {k: float(v) for k, v in d.get("times", {}).items()}
        except (json.JSONDecodeError, TypeError, ValueError):
            kept = {}
    present = {p.parent.name for p in out.glob("*/report.json")}
    merged = {k: v for k, v in {**kept, **times}.items() if k in present or k in times}
    write_json_atomic(file, {"quick": quick, "times": dict(sorted(merged.items()))})
    return dict(sorted(merged.items()))


def _preamble(times: dict[str, float], quick: bool, jobs: int = 1) -> str:
    lines = [
        "Generated by `make figures` (`python -m magcarrier.cli.figures`). Each section comes from one "
        "notebook in `notebooks/`; the numbers behind each figure are in the CSV files beside it.",
    ]
    if jobs > 1:
        lines.append(
            f"{jobs} notebooks ran at a time, so a time a notebook reports (planning, detection) "
            "was taken beside another notebook; `make bench` is the record of speed."
        )
    if quick:
        lines.append(
            "**Quick mode** (small parameters, as in `make test`): numbers are not the reproduction."
        )
    if times:
        total = sum(times.values())
        per = ", ".join(f"{k} {v:.1f} s" for k, v in times.items())
        lines.append(f"Notebook wall time: {total:.1f} s in all ({per}).")
    return "\n\n".join(lines)
