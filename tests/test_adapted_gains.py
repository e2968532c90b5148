"""The shipped adapted A-NPID gain files (``data/gains/anpid_adapted_<rule>.json``) hold the
γ the adaptation study chooses from its saved sweep (``data/studies/adaptation.json``) and
that sweep's failure onsets; the ``adapt`` command writes them from the saved sweep without
running it, and the analysis-only reader refuses a record that is not the study's."""

from __future__ import annotations

import json

import numpy as np
import pytest

from magcarrier.analysis import records
from magcarrier.control.gains import load_gains
from magcarrier.exceptions import RecordError
from magcarrier.experiments import adaptation as ad
from magcarrier.reporting.sections.adaptation import gain_note
from magcarrier.resources import data_dir

GAINS = ("gamma1", "gamma2", "gamma3")


@pytest.fixture(scope="module")
def record():
    rec = records.read(ad.STUDY_RECORD)
    assert rec is not None, f"no {ad.STUDY_RECORD}: regenerate with {ad.RECORD_COMMAND}"
    return rec


@pytest.fixture(scope="module")
def choice(record):
    return ad.chosen_from_record(ad.Params(), record, ad.STUDY_RECORD)


def _shipped(rule):
    path = data_dir("gains") / f"anpid_adapted_{rule}.json"
    kind, gains = load_gains(path)
    return kind, gains, json.loads(path.read_text(encoding="utf-8"))


@pytest.mark.parametrize("rule", ad.RULES)
def test_shipped_gains_hold_the_saved_sweeps_choice(rule, choice):
    chosen, onset = choice
    kind, gains, meta = _shipped(rule)
    assert kind == "anpid"
    fix = "regenerate with `python -m magcarrier.cli.adapt --write-gains data/gains`"
    assert {g: gains[g] for g in GAINS} == chosen[rule], fix
    # everything but γ is the rule's hand gains, the start of every swept run
    assert gains == {**ad.base_gains(rule), **chosen[rule]}, fix
    want = {g: (onset[rule, g] if np.isfinite(onset[rule, g]) else None) for g in GAINS}
    assert meta["boundary"] == want, fix
    assert meta["note"] == gain_note(rule, ad.Params())


@pytest.mark.parametrize("rule", ad.RULES)
def test_the_choice_is_zero_or_a_swept_value_a_margin_below_the_onset(rule, choice):
    p = ad.Params()
    chosen, onset = choice
    for g in GAINS:
        v = chosen[rule][g]
        assert v == 0.0 or v in p.gammas(rule)
        # 1e-9: the half-decade grid's round-off (10**0.5 steps from logspace)
        assert v * p.margin <= onset[rule, g] * (1 + 1e-9)


def test_the_record_stores_the_choice_of_its_own_sweep(record, choice):
    assert record["chosen"] == choice[0]


def test_a_record_of_other_parameters_is_refused(record):
    other = {**record, "params": {**record["params"], "margin": 3.0}}
    with pytest.raises(RecordError, match=r"x\.json: adaptation record .*other parameters: margin"):
        ad.chosen_from_record(ad.Params(), other, "x.json")
    with pytest.raises(RecordError, match="version"):
        ad.chosen_from_record(ad.Params(), {**record, "version": 0}, "x.json")


def test_a_record_whose_choice_is_not_its_sweeps_is_refused(record):
    wrong = {**record, "chosen": {r: dict.fromkeys(GAINS, 1.0) for r in ad.RULES}}
    with pytest.raises(ValueError, match="chosen γ are not its sweep's"):
        ad.chosen_from_record(ad.Params(), wrong, "x.json")


def test_a_record_missing_a_block_is_refused(record):
    short = {**record, "blocks": record["blocks"][1:]}
    with pytest.raises(ValueError, match="blocks miss"):
        ad.chosen_from_record(ad.Params(), short, "x.json")


@pytest.mark.slow
def test_the_adapt_command_writes_the_shipped_files_from_the_saved_sweep(tmp_path, capsys):
    from magcarrier.cli import adapt

    assert adapt.main(["--write-gains", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    # read back, not run: the source names the record
    assert out.startswith("read from `data/studies/adaptation.json`"), out
    for rule in ad.RULES:
        name = f"anpid_adapted_{rule}.json"
        written = (tmp_path / name).read_text(encoding="utf-8")
        assert written == (data_dir("gains") / name).read_text(encoding="utf-8"), name


@pytest.mark.slow
def test_the_adapt_command_runs_the_study_when_asked_to_recompute(tmp_path, capsys):
    from magcarrier.cli import adapt

    assert adapt.main(["--quick", "--recompute", "--write-gains", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("run here (asked to recompute)"), out
    res = ad.run(ad.Params.quick_params())
    for rule in ad.RULES:
        _, g = load_gains(tmp_path / f"anpid_adapted_{rule}.json")
        assert {k: g[k] for k in GAINS} == res.chosen[rule]
