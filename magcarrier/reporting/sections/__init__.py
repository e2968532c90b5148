"""The words, rows and figures of each experiment's report section.

Experiments compute; this package presents. ``magcarrier.reporting.sections.<name>``
belongs to ``magcarrier.experiments.<name>`` and turns its ``Result`` into what a reader
sees:

* ``section(result) -> (rows, notes)`` — the report rows
  (:class:`~magcarrier.reporting.report.Row`: the paper's value beside ours) and the
  Markdown notes, every number in them formatted from ``result``;
* ``figures(result) -> {stem: Figure}`` — the figures, drawn by the plotting module of the
  same name (:mod:`magcarrier.plotting`), saved as ``<stem>.png``.

The experiment keeps ``Params`` → ``run`` → ``Result`` and ``tables(result)`` (its CSV
data); :func:`magcarrier.reporting.publish.publish` joins the two. A scientist changing a
study edits the experiment; a writer changing a sentence edits its section. The modules
import the experiment they present (for its constants and types), never the reverse.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["gain_figures"]


def gain_figures(runs: Mapping[str, tuple[Any, str]], scale: float) -> dict[str, Figure]:
    """One figure per run of an adaptive controller's gains over time.

    The sections of the simulated control experiments (Fig 8, Fig 15) each show the
    A-NPID's k_p, k_i, k_d of some of their runs; this draws them all the same way
    (:func:`magcarrier.plotting.gains.plot_gains`, first particle, loop units).

    Parameters
    ----------
    runs : mapping of str to (SimResult, str)
        Figure stem → (the run, with its recorded ``gains``; the figure's title), in
        the order the figures are wanted.
    scale : float
        The system's output scale, A per loop unit (the gains are divided by it).

    Returns
    -------
    dict of str to Figure
        Stem → figure, in the order of ``runs``.
    """
    from magcarrier.plotting.gains import plot_gains  # lazy: rows need no matplotlib

    return {stem: plot_gains(run, scale, title=title) for stem, (run, title) in runs.items()}
