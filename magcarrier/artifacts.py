"""Writing figure and table files: the numbers behind every figure go beside it.

PNG figures are written at a fixed DPI with matplotlib's Agg backend; tables are
CSV with a header line naming each column and its unit (e.g. ``z_mm``).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

__all__ = [
    "DPI",
    "save_figure",
    "save_table",
    "save_tables",
    "write_bytes_atomic",
    "write_json_atomic",
]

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


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and durably.

    The bytes go to ``.<name>.tmp`` beside ``path``, are fsynced, then renamed over
    ``path`` with ``os.replace``: a reader sees the old file or the new one, never a
    partial one, even if the process is killed.

    Parameters
    ----------
    path : path
        Destination file.
    data : bytes
        Content.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def write_json_atomic(path: str | Path, payload: Mapping[str, Any]) -> Path:
    """Write ``payload`` as indented UTF-8 JSON to ``path`` atomically.

    Non-finite floats are written as ``null`` (strict JSON); numpy arrays and
    scalars, paths and dataclasses are converted.

    Parameters
    ----------
    path : path
        Destination file.
    payload : mapping
        JSON-able content.

    Returns
    -------
    Path
        ``path``.
    """
    text = json.dumps(_finite(payload), indent=2, ensure_ascii=False, default=_jsonable)
    return write_bytes_atomic(path, (text + "\n").encode("utf-8"))


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    if isinstance(x, np.generic):
        return _finite(x.item())
    if isinstance(x, Path):
        return str(x)
    if is_dataclass(x) and not isinstance(x, type):
        return _finite(asdict(x))
    return str(x)


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, Mapping):
        return {str(k): _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x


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
