"""Publish an experiment's result: its figures, tables and report section in one call.

Every notebook ends with :func:`publish`; see :mod:`magcarrier.experiments` for the
shape an experiment module has (``Params`` → ``run`` → ``Result``, ``tables``) and
:mod:`magcarrier.reporting.sections` for its presentation (``section``, ``figures``).
"""

from __future__ import annotations

import html
import importlib
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

from magcarrier.artifacts import save_figure, save_tables
from magcarrier.reporting.report import Row, format_value, write_section
from magcarrier.resources import source_root

__all__ = ["Published", "presentation", "publish"]


class Published(dict):
    """What :func:`publish` wrote: ``{"figures": [...], "tables": [...], "section": path}``.

    A dict of absolute paths, and what a notebook shows: as the last expression of a cell
    it displays the figures inline, the section's comparison table (the paper's value
    beside ours, with the ratio) and the notes, and the written files as a short footer
    (:meth:`_ipython_display_`; a plain Python prompt prints the dict).

    Parameters
    ----------
    figures : list of Path
        The PNG figures written.
    tables : list of Path
        The CSV tables written.
    section : Path
        The section file (``report.json``).
    title : str
        The section's heading.
    rows : sequence of Row
        The section's compared numbers.
    notes : str
        The section's Markdown notes.
    """

    def __init__(
        self,
        figures: list[Path],
        tables: list[Path],
        section: Path,
        title: str = "",
        rows: Sequence[Row] = (),
        notes: str = "",
    ) -> None:
        super().__init__(figures=figures, tables=tables, section=section)
        self.title = title
        self.rows = tuple(rows)
        self.notes = notes

    def table_html(self) -> str:
        """The comparison rows as an HTML table (item, quantity, paper, ours, unit, ratio, note).

        Returns
        -------
        str
            ``""`` when the section has no rows.
        """
        if not self.rows:
            return ""
        head = ("item", "quantity", "paper", "ours", "unit", "ours/paper", "note")
        cells = [
            (
                r.item,
                r.quantity,
                format_value(r.paper),
                format_value(r.ours),
                r.unit,
                "—" if r.ratio is None else f"{r.ratio:.3g}",
                r.note,
            )
            for r in self.rows
        ]
        th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
        body = "".join(
            "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>"
            for row in cells
        )
        caption = f"<caption>{html.escape(self.title)}</caption>" if self.title else ""
        return f"<table>{caption}<thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"

    def footer(self) -> str:
        """The written files, one Markdown line (paths relative to their common folder).

        Returns
        -------
        str
        """
        files = [*self["figures"], *self["tables"], self["section"]]
        folder = Path(self["section"]).parent
        names = ", ".join(f"`{Path(f).relative_to(folder)}`" for f in files)
        return f"Written to `{folder}`: {names}."

    def _ipython_display_(self) -> None:
        """Show the figures, the comparison table, the notes and the footer in a notebook."""
        from IPython.display import HTML, Image, Markdown, display

        for fig in self["figures"]:
            display(Image(filename=str(fig)))
        if self.rows:
            display(HTML(self.table_html()))
        if self.notes:
            display(Markdown(self.notes))
        display(Markdown(self.footer()))


def presentation(experiment: ModuleType) -> ModuleType:
    """The section module that presents ``experiment`` (same name, under ``sections``).

    Parameters
    ----------
    experiment : module
        ``magcarrier.experiments.<name>``.

    Returns
    -------
    module
        ``magcarrier.reporting.sections.<name>``.
    """
    name = experiment.__name__.rpartition(".")[2]
    return importlib.import_module(f"magcarrier.reporting.sections.{name}")


def publish(
    experiment: ModuleType, result: Any, out_dir: str | Path, key: str, title: str
) -> Published:
    """Save the figures and tables of ``result`` and write its report section.

    Parameters
    ----------
    experiment : module
        The experiment module (``magcarrier.experiments.<name>``), providing
        ``tables(result) -> {name: columns}``; its section module
        (:func:`presentation`) provides ``figures(result) -> {stem: Figure}`` and
        ``section(result) -> (rows, notes)``.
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
        The files written (PNG figures, CSV tables and ``report.json``); shown in a
        notebook as the figures, the comparison table and the notes.
    """
    import matplotlib.pyplot as plt  # lazy: matplotlib start-up is slow and only needed here

    out = Path(out_dir)
    if not out.is_absolute():
        out = (source_root() or Path.cwd()) / out
    out.mkdir(parents=True, exist_ok=True)
    shown = presentation(experiment)
    figs = []
    for stem, fig in shown.figures(result).items():
        figs.append(save_figure(fig, out, stem))
        plt.close(fig)
    tables = save_tables(out, experiment.tables(result))
    rows, notes = shown.section(result)
    section = write_section(out, key, title, rows, notes, figs)
    return Published(figs, tables, section, title=title, rows=rows, notes=notes)
