"""Publish an experiment's result: its figures, tables and report section in one call.

Every notebook ends with :func:`publish`; see :mod:`magcarrier.experiments` for the
shape an experiment module has (``section``, ``tables``, ``figures`` on its result).
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import Any

from magcarrier.artifacts import save_figure, save_tables
from magcarrier.reporting.report import write_section
from magcarrier.resources import source_root

__all__ = ["Published", "publish"]


class Published(dict):
    """What :func:`publish` wrote: ``{"figures": [...], "tables": [...], "section": path}``.

    A dict so that a notebook cell shows it; the paths are absolute.
    """


def publish(
    experiment: ModuleType, result: Any, out_dir: str | Path, key: str, title: str
) -> Published:
    """Save the figures and tables of ``result`` and write its report section.

    Parameters
    ----------
    experiment : module
        The experiment module (``magcarrier.experiments.<name>``), providing
        ``figures(result) -> {stem: Figure}``, ``tables(result) -> {name: columns}``
        and ``section(result) -> (rows, notes)``.
    result : object
        What ``experiment.run`` returned.
    out_dir : path
        The notebook's output folder (created). A relative path is taken from the
        repository root in a source checkout (else from the working directory), so a
        notebook writes to the same place from JupyterLab (kernel in ``notebooks/``),
        papermill and ``make figures``.
    key : str
        Sort key of the section in the report (e.g. ``"fig03"``).
    title : str
        Heading of the section.

    Returns
    -------
    Published
        The files written: PNG figures, CSV tables and ``report.json``.
    """
    import matplotlib.pyplot as plt  # lazy: matplotlib start-up is slow and only needed here

    out = Path(out_dir)
    if not out.is_absolute():
        out = (source_root() or Path.cwd()) / out
    out.mkdir(parents=True, exist_ok=True)
    figs = []
    for stem, fig in experiment.figures(result).items():
        figs.append(save_figure(fig, out, stem))
        plt.close(fig)
    tables = save_tables(out, experiment.tables(result))
    rows, notes = experiment.section(result)
    section = write_section(out, key, title, rows, notes, figs)
    return Published(figures=figs, tables=tables, section=section)
