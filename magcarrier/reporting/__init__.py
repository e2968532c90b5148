"""Reporting: report sections (rows and notes as JSON), ``figures/REPORT.md``, publishing.

An experiment's result is written by :func:`publish` (figures, tables, its report
section through :func:`write_section`); :func:`build_report` joins the sections into
``REPORT.md``. The notebook runner is :mod:`magcarrier.reporting.pipeline` (not
imported here; its command line is ``python -m magcarrier.cli.figures``).
"""

from magcarrier.reporting.publish import Published, publish
from magcarrier.reporting.report import Row, Section, build_report, load_sections, write_section

__all__ = [
    "Published",
    "Row",
    "Section",
    "build_report",
    "load_sections",
    "publish",
    "write_section",
]
