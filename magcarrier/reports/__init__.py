"""Report rows, notes and tables of each notebook, as library functions.

One module per notebook: :mod:`~magcarrier.reports.coil_field` (Fig 3),
:mod:`~magcarrier.reports.curve_fit` (Fig 4 / Eq 9),
:mod:`~magcarrier.reports.force_maps` (four-coil maps, Eq 10, the core factor),
:mod:`~magcarrier.reports.planning` (Fig 6), :mod:`~magcarrier.reports.tracking_sim`
(Fig 8), :mod:`~magcarrier.reports.vision` (Fig 11) and
:mod:`~magcarrier.reports.steady_state` (Fig 15). Each has a ``section`` function
that returns ``(rows, notes)`` for :func:`magcarrier.report.write_section`, and a
``tables`` function that returns the CSV columns (name → columns, units in the
column names) for :func:`save_tables`. The notebooks only call these, plot and save.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from numpy.typing import ArrayLike

from magcarrier.artifacts import save_table

__all__ = ["save_tables"]


def save_tables(out_dir: str | Path, tables: Mapping[str, Mapping[str, ArrayLike]]) -> list[Path]:
    """Save every table of ``tables`` as ``out_dir/<name>.csv``.

    Parameters
    ----------
    out_dir : path
        Output folder.
    tables : mapping of str to mapping of str to array_like
        Table name → columns (equal-length 1-D columns, units in the column names).

    Returns
    -------
    list of Path
        The written files, in the order of ``tables``.
    """
    return [save_table(out_dir, name, cols) for name, cols in tables.items()]
