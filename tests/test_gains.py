"""Gain files: every shipped file passes the schema; every kind of bad file is refused in one
line naming the file, the field and the value as written."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier.control.gains import (
    GAIN_SCHEMA,
    GAINS_DIR,
    KINDS,
    REQUIRED_GAINS,
    check_gains,
    load_gains,
    save_gains,
)
from magcarrier.exceptions import GainFileError

SHIPPED = sorted(p for p in GAINS_DIR.glob("*.json") if not p.name.startswith("rig"))


def _file(tmp_path, payload) -> str:
    path = tmp_path / "t.json"
    path.write_text(payload if isinstance(payload, str) else json.dumps(payload))
    return str(path)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_gain_file_passes(path):
    kind, gains = load_gains(path)
    assert kind in KINDS and set(REQUIRED_GAINS) <= set(gains)


def test_save_then_load_round_trips(tmp_path):
    gains = {"kp": 25.0, "ki": 5.0, "kd": 0.1, "tf": 0.03}
    path = save_gains(tmp_path / "g.json", "pid", gains, source="test")
    assert load_gains(path) == ("pid", gains)


@pytest.mark.parametrize(
    ("payload", "words"),
    [
        ({"controller": "pid", "gains": {"kpp": 25, "ki": 1, "kd": 0}}, ["gains.kpp", "'kp'"]),
        ({"controller": "pid", "gains": {}}, ["gains has no kp, ki, kd"]),
        ({"controller": "pid", "gains": {"kp": 1, "ki": 1}}, ["gains has no kd"]),
        ({"controller": "pid", "gains": {"kp": "abc", "ki": 1, "kd": 0}}, ["gains.kp = 'abc'", "not a number"]),
        ({"controller": "pid", "gains": {"kp": -25, "ki": 1, "kd": 0}}, ["gains.kp = -25", ">= 0"]),
        ({"controller": "pid", "gains": {"kp": True, "ki": 1, "kd": 0}}, ["gains.kp = True"]),
        ({"controller": "anpid", "gains": {"kp": 1, "ki": 1, "kd": 0, "tm": 0}}, ["gains.tm = 0", "> 0"]),
        ({"controller": "anpid", "gains": {"kp": 1, "ki": 1, "kd": 0, "adaptation": "mitt"}}, ["gains.adaptation = 'mitt'"]),
        ({"controller": "pid", "gains": {"kp": 1, "ki": 1, "kd": 0, "gamma1": 1}}, ["gains.gamma1", "pid gain file"]),
        ({"controller": "pdi", "gains": {"kp": 1}}, ["controller = 'pdi'"]),
        ({"gains": {"kp": 1}}, ["missing key 'controller'"]),
        ({"controller": "pid"}, ["missing key 'gains'"]),
        ({"controller": "pid", "gains": [1, 2]}, ["gains = [1, 2] is not an object"]),
        ([1, 2], ["a JSON list, not an object"]),
        ("{not json", ["not valid JSON"]),
    ],
)  # fmt: skip
def test_a_bad_gain_file_is_refused_naming_file_field_and_value(tmp_path, payload, words):
    path = _file(tmp_path, payload)
    with pytest.raises(GainFileError) as err:
        load_gains(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)
    assert isinstance(err.value, ValueError)


def test_a_missing_file_is_one_line(tmp_path):
    with pytest.raises(GainFileError, match="cannot read the gain file"):
        load_gains(tmp_path / "absent.json")


@given(
    name=st.sampled_from(sorted(GAIN_SCHEMA)),
    value=st.one_of(st.floats(allow_nan=True), st.integers(), st.text(max_size=5), st.booleans()),
)
def test_check_gains_accepts_exactly_what_the_schema_allows(name, value):
    """Property: a value passes iff it has the field's type and sign (checked independently)."""
    rule, _ = GAIN_SCHEMA[name]
    gains = {"kp": 1.0, "ki": 1.0, "kd": 0.0, name: value}
    if isinstance(rule, tuple):
        expected = value in rule
    elif isinstance(value, bool) or not isinstance(value, int | float):
        expected = False
    elif rule == "real":
        expected = value == value  # not NaN
    elif rule == ">=0":
        expected = value >= 0 and value != float("inf")
    else:
        expected = value > 0 and value != float("inf")
    try:
        check_gains("t.json", "anpid", gains)
        ok = True
    except GainFileError as err:
        ok = False
        assert str(err).startswith("t.json: gains.")
    assert ok == expected
