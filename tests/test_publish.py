"""What a notebook shows of a published result: figures inline, the comparison table, notes
and a footer of the files written (:class:`magcarrier.reporting.publish.Published`)."""

from __future__ import annotations

import types

import numpy as np
import pytest

from magcarrier.reporting.publish import Published, presentation
from magcarrier.reporting.report import Row

IPython_display = pytest.importorskip("IPython.display")


def _published(tmp_path, rows=(), notes=""):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot(np.arange(3))
    png = tmp_path / "fig.png"
    fig.savefig(png)
    plt.close(fig)
    csv = tmp_path / "t.csv"
    csv.write_text("a\n1\n")
    section = tmp_path / "report.json"
    section.write_text("{}")
    return Published([png], [csv], section, title="Fig 8", rows=rows, notes=notes)


def test_display_shows_figures_table_notes_and_footer(tmp_path, monkeypatch):
    rows = [Row("Fig 8D", "ISE x, test A", 0.21, 0.2205, "mm²·s", "ratio <1.1 & fine")]
    pub = _published(tmp_path, rows, notes="**why** it differs")
    shown = []
    monkeypatch.setattr(IPython_display, "display", lambda obj: shown.append(obj))
    pub._ipython_display_()
    kinds = [type(o).__name__ for o in shown]
    assert kinds == ["Image", "HTML", "Markdown", "Markdown"]
    assert shown[0].data[:8] == b"\x89PNG\r\n\x1a\n"  # the figure itself, inline
    table = shown[1].data
    assert "<th>paper</th>" in table and "<td>0.21</td>" in table and "<td>0.2205</td>" in table
    assert f"<td>{0.2205 / 0.21:.3g}</td>" in table  # ours/paper
    assert "ratio &lt;1.1 &amp; fine" in table  # escaped, not raw HTML
    assert shown[2].data == "**why** it differs"
    assert "`fig.png`" in shown[3].data and "`t.csv`" in shown[3].data


def test_a_section_without_rows_shows_no_table(tmp_path, monkeypatch):
    pub = _published(tmp_path)
    shown = []
    monkeypatch.setattr(IPython_display, "display", lambda obj: shown.append(obj))
    pub._ipython_display_()
    assert [type(o).__name__ for o in shown] == ["Image", "Markdown"]
    assert pub.table_html() == ""


def test_published_is_still_the_dict_of_paths(tmp_path):
    pub = _published(tmp_path)
    assert set(pub) == {"figures", "tables", "section"}
    assert pub["section"].name == "report.json"


def test_presentation_is_the_section_module_of_the_same_name():
    fake = types.ModuleType("magcarrier.experiments.coil_field")
    shown = presentation(fake)
    assert shown.__name__ == "magcarrier.reporting.sections.coil_field"
    assert callable(shown.section) and callable(shown.figures)
