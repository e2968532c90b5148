"""Helpers shared by the tests of report rows and tables."""

from __future__ import annotations

import numpy as np

from magcarrier.reporting.report import Row


def by_quantity(rows: list[Row]) -> dict[str, Row]:
    """Rows keyed by their ``quantity``."""
    return {r.quantity: r for r in rows}


def check_tables(tables: dict) -> None:
    """Every table's columns have one length."""
    for name, cols in tables.items():
        lengths = {len(np.asarray(v)) for v in cols.values()}
        assert len(lengths) == 1, (name, lengths)
