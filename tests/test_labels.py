"""One quantity, one label: the controller metrics of the ablation, the MPC comparison, the
adaptation study and the robustness sweep, built from their saved records, each name the
controller's gain set, the plant and the path, and no two rows of these sections share a
label; the label helper reads every field back from its text, so two labels differ
whenever a field does."""

from __future__ import annotations

import dataclasses
import re
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from magcarrier.analysis import records
from magcarrier.control.plant_draws import PlantPrior
from magcarrier.experiments import ablation, adaptation, mpc_comparison, robustness
from magcarrier.reporting.labels import (
    DEFAULT_PRIOR,
    DIFFERENCE,
    DISPLAY_NAMES,
    RATIO,
    Arm,
    SetupLabel,
    display_name,
    draws_text,
    gain_file,
    merge_same,
    prior_name,
    prior_note,
    setup_label,
    where_text,
)
from magcarrier.reporting.report import Row
from magcarrier.reporting.sections import ablation as ablation_shown
from magcarrier.reporting.sections import adaptation as adaptation_shown
from magcarrier.reporting.sections import mpc_comparison as mpc_shown
from magcarrier.reporting.sections import robustness as robustness_shown
from magcarrier.resources import data_dir
from magcarrier.sweep import spec_from_mapping
from magcarrier.validation import ParameterError

ROOT = Path(__file__).resolve().parents[1]

METRIC = re.compile(r"\b(ISE|SSE|steady-state error|max deviation|failed runs|success|objective)\b")
"""A row whose label names one of these reports a controller metric."""

CONTROLLERS = {*DISPLAY_NAMES.values(), *(c.split(" (")[0] for c in ablation.CELLS)}
"""The controllers' display names, and the ablation's cells (A-PID, A-NPID of a rule)."""

GAIN_SETS_WITHOUT_FILE = re.compile(r"^(defaults(, start-up [\w+]+)?|rig defaults)$")
"""The gain sets that are not a gain file: the MPC's settings."""


def _record(relative: str) -> tuple[dict, str]:
    path = ROOT / relative
    rec = records.read(path)
    if rec is None:
        pytest.skip(f"{relative} not shipped")
    return rec, str(path)


@pytest.fixture(scope="module")
def sections(tmp_path_factory):
    """Section → (rows, notes), from the saved records (robustness: its quick sweep)."""
    out = {}
    rec, path = _record(ablation.CACHE)
    out["ablation"] = ablation_shown.section(ablation.from_record(ablation.Params(), rec, path))
    rec, path = _record(mpc_comparison.CACHE)
    res = mpc_comparison.from_record(mpc_comparison.Params(), rec, path)
    out["mpc_comparison"] = mpc_shown.section(res)
    rec, path = _record("data/studies/adaptation.json")
    out["adaptation"] = adaptation_shown.section(
        adaptation.from_record(adaptation.Params(), rec, path)
    )
    store = tmp_path_factory.mktemp("sweep")
    res = robustness.run(robustness.Params(quick=True, store=store))
    out["robustness"] = robustness_shown.section(res)
    return out


def _metric_rows(sections):
    return [
        (name, r) for name, (rows, _) in sections.items() for r in rows if METRIC.search(r.quantity)
    ]


@pytest.mark.slow  # the sections of the saved studies: about 6 s
def test_no_two_rows_share_a_label(sections):
    where = {}
    for name, (rows, _) in sections.items():
        for r in rows:
            where.setdefault(r.quantity, []).append(name)
    across = {q: names for q, names in where.items() if len(set(names)) > 1}
    assert across == {}
    within = Counter(r.quantity for rows, _ in sections.values() for r in rows)
    assert [q for q, n in within.items() if n > 1] == []


@pytest.mark.slow  # the sections of the saved studies: about 6 s
def test_every_controller_metric_names_its_gain_set_plant_and_path(sections):
    found = _metric_rows(sections)
    # each section has such rows (a section that lost them would pass vacuously)
    assert {name for name, _ in found} == set(sections)
    shipped = {p.name for p in data_dir("gains").glob("*.json")}
    for name, r in found:
        label = SetupLabel.parse(r.quantity)  # raises unless of the helper's form
        for arm in label.arms:
            base = arm.controller.split(" (")[0]
            assert base in CONTROLLERS, (name, r.quantity)
            files = re.findall(r"[\w.]+\.json", arm.gains)
            assert files or GAIN_SETS_WITHOUT_FILE.match(arm.gains), (name, r.quantity)
            assert set(files) <= shipped, (name, r.quantity)
        # a prior and its draws, or a model and its seeds
        assert re.search(
            r"prior, (\d+ of )?\d+ draws|(model|rig), .*\d+ (noise )?seeds", label.plant
        ), (
            name,
            r.quantity,
        )
        assert "µm/s" in label.where, (name, r.quantity)
        # the controllers' display names, never the studies' lower-case kinds
        assert not re.search(r"\b(pid|anpid|mpc)\b", r.quantity.split("[")[0]), r.quantity


@pytest.mark.slow  # the sections of the saved studies: about 6 s
def test_each_prior_named_in_a_label_is_defined_in_its_notes(sections):
    for name, (rows, notes) in sections.items():
        named = {
            SetupLabel.parse(r.quantity).plant.split(", ")[0]
            for r in rows
            if METRIC.search(r.quantity) and " draws" in r.quantity
        }
        for prior in named:
            assert f"*{prior}*: " in notes, (name, prior)
    # the studies draw from the default prior: its definition is the prior's own text
    notes = sections["ablation"][1]
    assert prior_note(DEFAULT_PRIOR, PlantPrior()) in notes


@pytest.mark.slow  # the sections of the saved studies: about 6 s
def test_the_same_metric_elsewhere_says_what_differs(sections):
    """The A-NPID's wall-test SSE at 44 µm/s of the three sections that report it: each
    label names a gain set or plant the others do not."""
    rows = [
        (name, SetupLabel.parse(r.quantity))
        for name, r in _metric_rows(sections)
        if "SSE" in r.quantity.split(",")[0]
        and "44 µm/s" in r.quantity
        and "A-NPID" in r.quantity
        and DIFFERENCE not in r.quantity
        and RATIO not in r.quantity
    ]
    assert {name for name, _ in rows} == {"ablation", "mpc_comparison", "adaptation"}
    setups = [(lb.arms, lb.plant) for _, lb in rows]
    assert len(set(setups)) == len(setups)


@pytest.mark.slow  # the sections of the saved studies: about 6 s
def test_one_set_up_run_under_two_tests_is_one_row(sections):
    """The MPC takes no gain set: on Fig 8's tests A and C (the same path and speed, other
    gains for the PID and A-NPID) its runs are the same, printed once under both items."""
    rows, _ = sections["mpc_comparison"]
    mpc = [
        r for r in rows if r.quantity.startswith("mean ISE, MPC [") and "1000 µm/s" in r.quantity
    ]
    assert [r.item for r in mpc] == ["Fig 8 A, Fig 8 C"]
    # the PID's differ (hand and tuned gains): two rows
    pid = [
        r for r in rows if r.quantity.startswith("mean ISE, PID [") and "paper path" in r.quantity
    ]
    assert [r.item for r in pid] == ["Fig 8 A", "Fig 8 B", "Fig 8 C"]


def test_rows_of_one_label_merge_only_when_they_agree():
    a, b = Row("Fig 8 A", "q", "—", 1.0, "µm", "n"), Row("Fig 8 C", "q", "—", 1.0, "µm", "n")
    other = Row("Fig 8 B", "r", "—", 2.0, "µm")
    merged = merge_same([a, other, b, b])
    assert [(r.item, r.quantity) for r in merged] == [("Fig 8 A, Fig 8 C", "q"), ("Fig 8 B", "r")]
    assert merged[0].note == "n" and merged[0].ours == 1.0
    with pytest.raises(ParameterError, match="one value per label"):
        merge_same([a, dataclasses.replace(b, ours=1.5)])
    with pytest.raises(ParameterError, match="one value per label"):
        merge_same([a, dataclasses.replace(b, unit="mm")])


# --- the helper ----------------------------------------------------------------------

_TEXT = st.text(alphabet="ab −/(),:+µ0", min_size=1, max_size=12).map(str.strip).filter(bool)
_METRIC = _TEXT.map(lambda s: s.replace(",", "")).map(str.strip).filter(bool)
_ARMS = st.lists(st.builds(Arm, _TEXT, _TEXT), min_size=1, max_size=3).map(tuple)


@st.composite
def _labels(draw):
    arms = draw(_ARMS)
    op = draw(st.sampled_from((DIFFERENCE, RATIO))) if len(arms) > 1 else DIFFERENCE
    return SetupLabel(draw(_METRIC), arms, draw(_TEXT), draw(_TEXT), op)


@given(_labels())
def test_a_label_reads_back_as_its_fields(label):
    assert SetupLabel.parse(label.text) == label


@given(_labels(), st.sampled_from(("metric", "arms", "plant", "where", "op")), st.data())
def test_labels_differ_whenever_a_field_does(label, field, data):
    new = {
        "metric": _METRIC,
        "arms": _ARMS,
        "plant": _TEXT,
        "where": _TEXT,
        "op": st.just(RATIO if label.op == DIFFERENCE else DIFFERENCE),
    }[field]
    value = data.draw(new)
    if field == "op" and len(label.arms) == 1:
        return  # one arm has no operator
    if field == "arms" and len(value) == 1:
        other = dataclasses.replace(label, arms=value, op=DIFFERENCE)
    else:
        other = dataclasses.replace(label, **{field: value})
    if other != label:
        assert other.text != label.text


def test_the_helpers_build_the_fields():
    assert display_name("anpid") == "A-NPID" and display_name("mpc") == "MPC"
    assert gain_file("tuned") == "anpid_tuned.json"
    assert gain_file("hand", "pid") == "linear part of anpid_hand.json"
    assert prior_name(PlantPrior(), "x") == DEFAULT_PRIOR
    assert prior_name(PlantPrior().describe(), "x") == DEFAULT_PRIOR
    assert prior_name(PlantPrior(model="full"), "MPC prior") == "MPC prior"
    assert prior_note("p", PlantPrior()) == f"*p*: {PlantPrior().describe()}"
    assert draws_text("p", 20) == "p, 20 draws"
    assert draws_text("p", 20, 3) == "p, 20 draws, draw seed 3"
    assert draws_text("p", 20, used=9, which="the PID did not fail") == (
        "p, 9 of 20 draws the PID did not fail"
    )
    assert where_text("paper", 1e-3, meniscus=False) == "paper path at 1000 µm/s, no meniscus"
    assert where_text("wall_goal", 44e-6, meniscus=True) == "wall_goal path at 44 µm/s, meniscus on"
    assert where_text("straight", (5e-4, 1e-3)) == "straight path at 500/1000 µm/s"
    two = setup_label("m", (Arm("A", "x"), Arm("B", "y")), "p", "w", op=RATIO)
    assert two == "m, A [x] / B [y]; p; w"


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: Arm("", "x"), "controller"),
        (lambda: Arm(" A", "x"), "controller"),
        (lambda: Arm("A", "x; y"), "gains"),
        (lambda: Arm("A [1]", "x"), "controller"),
        (lambda: SetupLabel("mean, ISE", (Arm("A", "x"),), "p", "w"), "metric"),
        (lambda: SetupLabel("m", (), "p", "w"), "arms"),
        (lambda: SetupLabel("m", [Arm("A", "x")], "p", "w"), "arms"),
        (lambda: SetupLabel("m", (Arm("A", "x"),), "", "w"), "plant"),
        (lambda: SetupLabel("m", (Arm("A", "x"),), "p", "w]"), "where"),
        (lambda: SetupLabel("m", (Arm("A", "x"), Arm("B", "y")), "p", "w", " + "), "op"),
        (lambda: SetupLabel("m", (Arm("A", "x"),), "p", "w", RATIO), "op"),
        (lambda: SetupLabel.parse("m, A [x]; p"), "label"),
        (lambda: SetupLabel.parse("m A [x]; p; w"), "label"),
        (lambda: SetupLabel.parse("m, A x; p; w"), "label"),
        (lambda: SetupLabel.parse("m, A [x] + B [y]; p; w"), "label"),
        (lambda: SetupLabel.parse("m, A [x] − B [y] / C [z]; p; w"), "label"),
        (lambda: display_name("lqr"), "kind"),
        (lambda: gain_file("hand", "mpc"), "kind"),
        (lambda: draws_text("p", 0), "n"),
        (lambda: draws_text("p", 5, -1), "seed"),
        (lambda: draws_text("p", 5, used=6), "used"),
        (lambda: where_text("paper", 0.0), "speed"),
        (lambda: where_text("paper", ()), "speed"),
    ],
)
def test_bad_fields_are_rejected_by_name(make, name):
    with pytest.raises(ParameterError) as err:
        make()
    assert err.value.name == name


def test_a_section_rejects_a_controller_or_test_it_does_not_know():
    spec = spec_from_mapping(
        {
            "sweep": {"name": "t", "model": "paper", "design": "one_at_a_time", "seeds": 2},
            "scenes": {"names": ["straight"]},
            "speeds": {"values": [1e-3]},
            "controllers": [{"name": "fast", "kind": "anpid", "gains": "anpid_tuned.json"}],
            "disturbances": {"noise_std": [1e-6]},
        }
    )
    # a controller whose name is not its kind keeps its name beside the display name
    assert robustness_shown.controller_name(spec, "fast") == "A-NPID (fast)"
    with pytest.raises(ParameterError, match="controller"):
        robustness_shown.controller_name(spec, "pid")
    res = mpc_comparison.Result(
        mpc_comparison.Params(n_draws=2, rig=False), (), ["Fig 9 X"], {}, {}, None, {}
    )
    with pytest.raises(ParameterError, match="label"):
        mpc_shown._rows_of_test(res, "Fig 9 X", {}, [])
