"""A study's saved record: versioned JSON, written atomically, checked when read back.

A study longer than a notebook's budget (e.g. :mod:`magcarrier.experiments.rig_calibration`,
run in full by ``make bench``) saves its per-trial results as a *record*, a JSON object
with the ``version`` of its layout, the ``params`` it was made with and its data; the
notebook reads the record back and rebuilds the study's result from it when it is of the
notebook's parameters. This module is the part no study owns: :func:`write` (atomic,
UTF-8), :func:`read` (UTF-8; a missing or unreadable file is no record),
:func:`check` / :func:`problem`, which refuse a record of another version, of other
parameters, or without the lists the study needs (:class:`Series`), and :func:`obtain`,
a study's entry point: the record's result when it applies, else the study run here with
a ``source`` that says why. :func:`checkout_path` finds a record shipped in the source
checkout, :func:`plain` puts parameters in the form a record read back holds, and
:func:`encode_rows` / :func:`decode_rows` write arrays a line of text per row. Which
fields and arms a record has, and how they map to a result, is the study's.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from magcarrier.artifacts import write_json_atomic
from magcarrier.exceptions import RecordError
from magcarrier.resources import source_root

__all__ = [
    "Series",
    "check",
    "checkout_path",
    "decode_rows",
    "encode_rows",
    "obtain",
    "plain",
    "problem",
    "read",
    "write",
]

T = TypeVar("T")


@dataclass(frozen=True)
class Series:
    """Lists a record must hold: ``record[group][key]`` for each of ``keys``, or with
    ``arms``, ``record[group][key][arm]`` for each key and arm, of ``count`` values each.

    Parameters
    ----------
    group : str
        Top-level key of the record holding the lists (e.g. ``"closed_loop"``).
    keys : tuple of str
        Keys inside ``group`` (e.g. ``("ise_mm2s", "sse_um")``).
    count : int
        Values each list must have.
    count_name : str
        What ``count`` is, as the error names it (e.g. ``"n_seeds"``).
    arms : tuple of str
        Arms each key holds a list of; empty: each key is one list.
    """

    group: str
    keys: tuple[str, ...]
    count: int
    count_name: str
    arms: tuple[str, ...] = ()

    def problem(self, record: Mapping[str, Any], what: str) -> str | None:
        """What ``record`` lacks of these lists (a clause starting with ``what``), or None."""
        group = record.get(self.group)
        if not isinstance(group, dict):
            return f"{what} has no {self.group!r}"
        # the report's words for a group: "closed_loop" is the "closed-loop" arm
        label = self.group.replace("_", "-")
        for key in self.keys:
            values = group.get(key)
            for arm in self.arms or (None,):
                v = values if arm is None else values.get(arm) if isinstance(values, dict) else None
                n = len(v) if isinstance(v, list) else 0
                if n == self.count:
                    continue
                where = (
                    f"{label} {key!r} has {n}"
                    if arm is None
                    else f"{label} arm {arm!r} has {n} {key}"
                )
                return f"{what}'s {where} values, expected {self.count_name} = {self.count}"
        return None

    def lists(self, get: Callable[[str, str], ArrayLike]) -> dict[str, dict[str, list]]:
        """``record[group]`` of these lists: ``{key: {arm: get(key, arm) as a list}}``
        (keys, then arms, in their order: the record's layout on disk)."""
        return {k: {a: np.asarray(get(k, a)).tolist() for a in self.arms} for k in self.keys}

    def arrays(
        self, record: Mapping[str, Any], dtypes: Mapping[str, type] | None = None
    ) -> dict[tuple[str, str], NDArray]:
        """``(key, arm) → array`` of ``record[group]``, as :meth:`lists` wrote it (dtype per
        key from ``dtypes``, default float)."""
        group, dt = record[self.group], dtypes or {}
        return {
            (k, a): np.asarray(group[k][a], dtype=dt.get(k, float))
            for k in self.keys
            for a in self.arms
        }


def write(path: str | Path, record: Mapping[str, Any]) -> Path:
    """Write ``record`` as UTF-8 JSON to ``path`` atomically
    (:func:`magcarrier.artifacts.write_json_atomic`: a reader sees the old file or the new
    one; non-finite floats become ``null``).

    Parameters
    ----------
    path : path
        Destination file.
    record : mapping
        JSON-able content, with a ``version``.

    Returns
    -------
    Path
        ``path``.
    """
    if "version" not in record:
        raise RecordError(f"{path}: a record needs a 'version' (of its layout)")
    return write_json_atomic(path, record)


def read(path: str | Path, at: Sequence[str] = ()) -> dict[str, Any] | None:
    """The JSON object in ``path`` (read as UTF-8), or the one nested under the keys ``at``.

    Parameters
    ----------
    path : path
        A JSON file.
    at : sequence of str
        Keys from the file's top level down to the record (e.g. ``("benchmarks",
        "calibration", "record")`` in a ``results.json`` of ``make bench``).

    Returns
    -------
    dict or None
        None when the file does not exist, is not UTF-8 JSON, or holds no object there
        (no record: the caller runs the study instead).
    """
    path = Path(path)
    if not path.is_file():
        return None
    try:
        data: Any = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    for key in at:
        data = data.get(key) if isinstance(data, dict) else None
    return data if isinstance(data, dict) else None


def problem(
    record: Any,
    *,
    what: str,
    version: int,
    params: Mapping[str, Any] | None = None,
    series: Sequence[Series] = (),
) -> str | None:
    """Why ``record`` is not one of this layout, as one clause starting with ``what``.

    Parameters
    ----------
    record : object
        The record as read back from JSON.
    what : str
        The record's name in the clause (e.g. ``"calibration record"``).
    version : int
        The layout's version; a record of another one is refused (a record of an older
        study, not converted: its study is run again).
    params : mapping, optional
        The JSON-able parameters the record must have been made with (its ``params``).
    series : sequence of Series
        The lists it must hold.

    Returns
    -------
    str or None
        The first problem found (version, parameters, then each series), or None.
    """
    if not isinstance(record, dict):
        return f"{what} is not a JSON object"
    if record.get("version") != version:
        return f"{what} version {record.get('version')!r}, expected {version}"
    if params is not None and record.get("params") != params:
        got = record.get("params")
        got = got if isinstance(got, dict) else {}
        diff = sorted(k for k in {**got, **params} if got.get(k) != params.get(k))
        return f"{what} was made with other parameters: {', '.join(diff)}"
    for s in series:
        found = s.problem(record, what)
        if found is not None:
            return found
    return None


def check(record: Any, path: str | Path | None = None, **layout: Any) -> None:
    """Raise unless ``record`` is of the layout (:func:`problem`'s keywords).

    Parameters
    ----------
    record : object
        The record as read back from JSON.
    path : path, optional
        The file it was read from, named in the error.
    **layout
        ``what``, ``version``, ``params``, ``series`` of :func:`problem`.

    Raises
    ------
    RecordError
        One line: ``"<path>: <what> ..."``, naming the file and what is wrong.
    """
    found = problem(record, **layout)
    if found is not None:
        raise RecordError(f"{path}: {found}" if path else found)


def checkout_path(relative: str | Path) -> Path | None:
    """``relative`` in the source checkout, or None when the package is installed.

    Parameters
    ----------
    relative : path
        E.g. ``"data/studies/ablation.json"``.

    Returns
    -------
    Path or None
    """
    root = source_root()
    return None if root is None else root / relative


def plain(value: Any) -> Any:
    """``value`` as a record read back from JSON holds it (tuples as lists), for comparing
    a study's parameters with a record's.

    Parameters
    ----------
    value : object
        JSON-able (dicts, lists, tuples, numbers, strings, bools, None).

    Returns
    -------
    object
    """
    return json.loads(json.dumps(value))


def encode_rows(a: ArrayLike) -> str | list[str]:
    """An array of shape (S,) or (G, S) as one line of text per row.

    The values are separated by spaces, floats as their ``repr`` (exact, with
    ``inf``/``nan``: JSON has neither), booleans as 0/1. One line per row keeps an
    indented JSON file a line per row, not per number.

    Parameters
    ----------
    a : array_like, shape (S,) or (G, S)

    Returns
    -------
    str or list of str
        One line for a 1-D array, a list of lines for a 2-D one.
    """
    a = np.asarray(a)

    def line(row: NDArray) -> str:
        if row.dtype == bool:
            return " ".join("1" if v else "0" for v in row)
        return " ".join(repr(float(v)) for v in row)

    return line(a) if a.ndim == 1 else [line(r) for r in a]


def decode_rows(text: str | list[str], dtype: type = float) -> NDArray:
    """:func:`encode_rows`' text as an array.

    Parameters
    ----------
    text : str or list of str
    dtype : {float, bool}

    Returns
    -------
    ndarray, shape (S,) or (G, S)
    """
    rows = [text] if isinstance(text, str) else text
    vals = [[float(v) for v in r.split()] for r in rows]
    out = np.asarray(vals, dtype=float).astype(dtype)
    return out[0] if isinstance(text, str) else out


def _with_source(result: Any, source: str) -> Any:
    return replace(result, source=source)


def obtain(
    path: str | Path | None,
    *,
    problem: Callable[[dict[str, Any]], str | None],
    load: Callable[[dict[str, Any]], T],
    run: Callable[[], T],
    skip: str | None = None,
    at: Sequence[str] = (),
    stale: tuple[type[Exception], ...] = (),
    mark: Callable[[T, str], T] = _with_source,
) -> T:
    """A study's result: from its saved record when the record applies, else run here.

    Parameters
    ----------
    path : path or None
        The record's file (None: there is none, e.g. in an installed package).
    problem : callable
        ``record -> clause or None``: why the record is not of the study asked for
        (e.g. :func:`problem` with the study's layout).
    load : callable
        ``record -> result``, for a record that applies.
    run : callable
        ``() -> result``: the study run here.
    skip : str, optional
        Why the record is not read at all (e.g. ``"asked to recompute"``); None: read it.
    at : sequence of str
        Keys down to the record inside the file (:func:`read`).
    stale : tuple of exception types
        Errors of ``load`` that mean the record does not apply (their message is the
        reason given); others propagate.
    mark : callable
        ``(result, source) -> result`` with its ``source`` set (default
        :func:`dataclasses.replace`).

    Returns
    -------
    object
        ``load``'s result, or ``run``'s with ``source`` ``"run here (<why>)"``: ``skip``,
        ``"no saved record"`` or ``"the saved record does not apply: <clause>"``.
    """
    why = skip
    if why is None:
        why = "no saved record"
        record = None if path is None else read(path, at)
        if record is not None:
            found = problem(record)
            if found is None:
                try:
                    return load(record)
                except stale as err:
                    found = str(err)
            why = f"the saved record does not apply: {found}"
    return mark(run(), f"run here ({why})")
