"""Writing figure and table files: the numbers behind every figure go beside it.

PNG figures are written at a fixed DPI with matplotlib's Agg backend; tables are
CSV with a header line naming each column and its unit (e.g. ``z_mm``).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = ["DPI", "save_figure", "save_table"]

DPI = 130


def save_figure(fig: Figure, out_dir: str | Path, name: str) -> Path:
    """Save ``fig`` as ``out_dir/name.png`` at :data:`DPI` and return the path.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    out_dir : path
        Output folder (created).
    name : str
        File stem.

    Returns
    -------
    Path
        The written PNG.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.png"
    fig.savefig(path, dpi=DPI, bbox_inches="tight", metadata={"Software": None})
    return path


def save_table(out_dir: str | Path, name: str, columns: Mapping[str, ArrayLike]) -> Path:
    """Save equal-length 1-D columns as ``out_dir/name.csv`` and return the path.

    Parameters
    ----------
    out_dir : path
        Output folder.
    name : str
        File stem.
    columns : mapping of str to array_like, each of shape (n,)
        Column name (with its unit, e.g. ``"z_mm"``) to values.

    Returns
    -------
    Path
        The written CSV.

    Raises
    ------
    ValueError
        When the columns are not all 1-D of one length.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(columns)
    arrays = [np.atleast_1d(np.asarray(columns[k])) for k in names]
    n = {a.shape[0] for a in arrays}
    if len(n) != 1 or any(a.ndim != 1 for a in arrays):
        shapes = {k: a.shape for k, a in zip(names, arrays, strict=True)}
        raise ValueError(f"columns must all be 1-D of one length, got shapes {shapes}")
    path = out / f"{name}.csv"
    data = np.column_stack([a.astype(object) for a in arrays])
    with path.open("w") as fh:
        fh.write(",".join(names) + "\n")
        for row in data:
            fh.write(",".join(_cell(v) for v in row) + "\n")
    return path


def _cell(v: object) -> str:
    if isinstance(v, float | np.floating):
        return f"{float(v):.9g}"
    return str(v)
