"""Key outputs against the stored regression table ``tests/data/regression.json``.

Every case of :data:`tests.regression.CASES` (Fig 8 ISE, Fig 15 SSE, the Eq 9 cubic, the
APF path on the paper scene, the detector on a real brightfield frame) is recomputed and
compared with its stored value; a value that moved fails with the stored and the new number
and the tolerance. These tests only read the table. When a number moves on purpose, write
it anew and commit the table with the change::

    .venv/bin/python -m tests.regression --write
"""

from __future__ import annotations

import copy

import pytest

from tests import regression

STORED = regression.load()
CASES = {c.name: c for c in regression.CASES}


def test_table_holds_every_case_as_the_generator_describes_it():
    stored = STORED["cases"]
    assert sorted(stored) == sorted(CASES), "stale table: run python -m tests.regression --write"
    for name, case in CASES.items():
        entry = stored[name]
        assert {k: entry[k] for k in ("produced_by", "unit", "tolerance")} == {
            k: v for k, v in regression.entry(case, {}).items() if k != "values"
        }, f"{name}: the stored description differs from tests/regression.py"
        assert entry["values"], f"{name}: no values stored"


@pytest.mark.parametrize("name", sorted(CASES))
def test_key_output_unchanged(name):
    moved = regression.compare(name, STORED["cases"][name], regression.compute(CASES[name]))
    if moved:
        pytest.fail(
            "moved from the stored table (if on purpose: python -m tests.regression --write)\n  "
            + "\n  ".join(moved),
            pytrace=False,
        )


@pytest.mark.parametrize("name", sorted(CASES))
def test_comparison_fails_on_a_perturbed_value(name):
    """Every stored value, pushed just past its tolerance, is caught: the check can fail."""
    entry = STORED["cases"][name]
    tol = entry["tolerance"]
    for key, value in entry["values"].items():
        step = 2.0 * max(tol["rel"] * abs(value), tol["abs"]) or 1.0  # a count: one more
        for moved_value in (value + step, value - step):
            new = copy.deepcopy(entry["values"])
            new[key] = moved_value
            found = regression.compare(name, entry, new)
            assert len(found) == 1 and found[0].startswith(f"{name}.{key}: stored"), found
            assert repr(float(value)) in found[0] and repr(float(moved_value)) in found[0]
        assert regression.compare(name, entry, entry["values"]) == []


def test_comparison_fails_on_a_lost_or_new_output_and_on_nan():
    entry = {
        "unit": "m",
        "tolerance": {"rel": 1e-9, "abs": 0.0, "why": ""},
        "values": {"a": 1.0, "b": 2.0},
    }
    assert regression.compare("c", entry, {"a": 1.0, "b": 2.0 * (1 + 5e-10)}) == []
    assert regression.compare("c", entry, {"a": 1.0}) == ["c.b: no longer computed"]
    assert regression.compare("c", entry, {"a": 1.0, "b": 2.0, "z": 0.0}) == [
        "c.z: not in the stored table"
    ]
    assert regression.compare("c", entry, {"a": float("nan"), "b": 2.0})[0].startswith("c.a:")
