"""The claims ledger: statuses computed from the numbers and the stated tolerance, what was
fitted named, evidence read from a dataset, and the ledger files the report opens with."""

from __future__ import annotations

import csv
import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier.reporting.claims import (
    EVIDENCE,
    LEDGER_COLUMNS,
    STATUSES,
    Claim,
    evidence_of,
    judge,
)
from magcarrier.reporting.report import Row, build_report, load_sections, write_section
from magcarrier.validation import ParameterError


def test_statuses_follow_the_tolerance_and_what_was_fitted():
    assert judge(1.0, 1.05, rtol=0.1).status == "reproduced"
    assert judge(1.0, 1.2, rtol=0.1).status == "not reproduced"
    assert judge(1.0, 1.05, rtol=0.1, fitted="k_p").status == "matched by fitting"
    assert judge(1.0, 1.2, rtol=0.1, fitted="k_p").status == "not reproduced"
    assert judge(None, 3.0).status == "beyond the paper"
    assert judge("read from figure only", 3.0).status == "beyond the paper"
    assert judge(0.0, 1e-4, atol=1e-3).status == "reproduced"
    assert judge(1.0, "n/a", rtol=0.1).status == "not reproduced"


def test_basis_states_ratio_tolerance_and_fit():
    c = judge(
        0.34, 0.71, rtol=0.25, fitted="k_p, to the closed-loop rate", evidence="simulated rig"
    )
    assert c.evidence == "simulated rig"
    assert c.basis == "fitted: k_p, to the closed-loop rate; ours/paper = 2.09, outside ±25 %"


@given(
    paper=st.floats(min_value=-1e6, max_value=1e6).filter(lambda x: abs(x) > 1e-9),
    ours=st.floats(min_value=-1e6, max_value=1e6),
    rtol=st.floats(min_value=0, max_value=2),
)
def test_reproduced_iff_within_the_relative_tolerance(paper, ours, rtol):
    within = abs(ours - paper) <= rtol * abs(paper)
    assert (judge(paper, ours, rtol=rtol).status == "reproduced") == within


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"rtol": -0.1}, "rtol"), ({"atol": float("nan")}, "atol"), ({}, "rtol")],
)
def test_bad_tolerances_are_refused(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        judge(1.0, 1.0, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"status": "proven", "evidence": "model", "basis": "x"}, "status"),
        ({"status": "reproduced", "evidence": "hunch", "basis": "x"}, "evidence"),
        ({"status": "reproduced", "evidence": "model", "basis": " "}, "basis"),
    ],
)
def test_claim_vocabulary_is_closed(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        Claim(**kwargs)


def test_evidence_comes_from_the_dataset():
    assert evidence_of({"rig": "simulated", "board": "simavr"}) == "simulated rig"
    assert evidence_of({"rig": "hardware"}) == "hardware dataset"
    assert set(EVIDENCE) >= {evidence_of({}), evidence_of({"rig": "simulated"})}


def test_ledger_and_report_summary(tmp_path):
    rows = [
        Row("Fig 8D", "ISE x, test A", 0.21, 0.22, "mm²·s", "n", judge(0.21, 0.22, rtol=0.1)),
        Row("Fig 3A", "B at the face", None, 46.0, "mT", "set-up"),  # no claim
        Row("Fig 13", "ISE, 35 µm/s", 0.34, 0.71, "mm²·s", "", judge(0.34, 0.71, rtol=0.25, fitted="k_p")),
    ]  # fmt: skip
    write_section(tmp_path / "a", "fig08", "Fig 8", rows, "notes")
    ((_, sec),) = load_sections(tmp_path)
    assert sec.rows == tuple(rows)  # the claim survives the JSON round trip
    report = build_report(tmp_path).read_text()
    assert report.index("## Claims") < report.index("## Fig 8")
    assert (
        "2 claims (`claims.csv`, `claims.json`): 1 reproduced, 0 matched by fitting, 1 not reproduced"
        in report
    )
    with open(tmp_path / "claims.csv", newline="") as f:
        recs = list(csv.DictReader(f))
    assert [r["status"] for r in recs] == ["reproduced", "not reproduced"]
    assert list(recs[0]) == list(LEDGER_COLUMNS)
    data = json.loads((tmp_path / "claims.json").read_text())
    assert data["columns"] == LEDGER_COLUMNS and len(data["claims"]) == 2
    assert all(r["status"] in STATUSES for r in data["claims"])
