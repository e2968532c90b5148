"""A study's saved record: written and read back, checked against its layout, the entry
point that reads it or runs the study (and says why), arrays as lines of text."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from magcarrier.analysis import records
from magcarrier.resources import source_root


@dataclasses.dataclass(frozen=True)
class _Result:
    value: float
    source: str = "run here"


def _obtain(path, **kw):
    return records.obtain(
        path,
        problem=lambda rec: None if rec.get("value") is not None else "record has no value",
        load=lambda rec: _Result(rec["value"], "saved record"),
        run=lambda: _Result(-1.0),
        **kw,
    )


def test_obtain_reads_a_record_that_applies_and_says_why_it_ran_otherwise(tmp_path):
    good = records.write(tmp_path / "good.json", {"version": 1, "value": 2.5})
    assert _obtain(good) == _Result(2.5, "saved record")
    assert _obtain(good, skip="asked to recompute").source == "run here (asked to recompute)"
    assert _obtain(None).source == "run here (no saved record)"
    assert _obtain(tmp_path / "missing.json").source == "run here (no saved record)"
    bad = records.write(tmp_path / "bad.json", {"version": 1})
    assert _obtain(bad).source == "run here (the saved record does not apply: record has no value)"


def test_obtain_reads_a_nested_record_and_turns_stale_loads_into_a_reason(tmp_path):
    path = records.write(tmp_path / "results.json", {"version": 1, "at": {"value": 1.0}})
    assert _obtain(path, at=("at",)).value == 1.0

    def stale(rec):
        raise ValueError("the code no longer reproduces it")

    kw = {"problem": lambda rec: None, "load": stale, "run": lambda: _Result(0.0), "at": ("at",)}
    got = records.obtain(path, stale=(ValueError,), **kw)
    assert (
        got.source == "run here (the saved record does not apply: the code no longer reproduces it)"
    )
    with pytest.raises(ValueError, match="no longer"):
        records.obtain(path, **kw)  # not declared stale: the error is the caller's
    marked = records.obtain(None, **kw, mark=lambda r, s: (r, s))
    assert marked == (_Result(0.0), "run here (no saved record)")


def test_checkout_path_and_plain_parameters():
    root = source_root()
    want = None if root is None else root / "data/studies/x.json"
    assert records.checkout_path("data/studies/x.json") == want
    assert records.plain({"a": (1, 2.5), "b": {"c": (True, None)}}) == {
        "a": [1, 2.5],
        "b": {"c": [True, None]},
    }


def test_rows_of_text_round_trip_exactly():
    a = np.array([[0.1, np.inf, -3e-17], [np.nan, 1.0, 2.0]])
    text = records.encode_rows(a)
    assert isinstance(text, list) and len(text) == 2
    np.testing.assert_array_equal(records.decode_rows(text), a)
    flags = np.array([True, False, True])
    assert records.encode_rows(flags) == "1 0 1"
    assert records.decode_rows("1 0 1", bool).tolist() == [True, False, True]


def test_a_record_needs_its_version_and_layout(tmp_path):
    with pytest.raises(ValueError, match="version"):
        records.write(tmp_path / "x.json", {"value": 1})
    rec = {"version": 2, "params": {"n": 3}, "g": {"k": [1, 2]}}
    series = (records.Series("g", ("k",), 2, "n"),)
    assert records.problem(rec, what="r", version=2, params={"n": 3}, series=series) is None
    assert "version 2, expected 1" in records.problem(rec, what="r", version=1)
    assert "other parameters: n" in records.problem(rec, what="r", version=2, params={"n": 4})
